"""The pre-screener interface of similarity matching (step 2 of the method), and the ablation.

Every pre-screener answers ``candidates(category, k, cloud=None) -> list of model ids``
(:class:`PreScreener`); :class:`NoPreScreener` answers the whole database (the paper's ablation).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.clouds import ObjectCloud


@runtime_checkable
class PreScreener(Protocol):
    """Proposes the database models worth registering to an object."""

    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        """Up to ``k`` model ids, most promising first."""
        ...


class NoPreScreener:
    """Every model of the database (the paper's ablation without the pre-screen)."""

    def __init__(self, database: ObjectDatabase) -> None:
        self.database = database

    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        """All ids, whatever ``k`` is."""
        return list(self.database.ids())
