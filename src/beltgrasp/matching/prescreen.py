"""Pre-screeners: which few database models are worth registering to an object (step 2 of the method).

Similarity matching registers only the candidates a pre-screener proposes. All answer
``candidates(category, k, cloud=None) -> list of model ids``
(:class:`~beltgrasp.matching.prescreen_interface.PreScreener`):

* ``"offline"`` (the default, :class:`~beltgrasp.matching.prescreen_offline.OfflinePreScreener`): no
  network, milliseconds; only models of the object's or a related category
  (:mod:`~beltgrasp.matching.prescreen_categories`; others only when the database holds none), ranked
  by the extents of the object's visible part against each model's extents seen from a similar
  elevation; an object of category "unknown" by shape alone. Without a cloud it ranks by category.
* ``"llm"`` (:class:`~beltgrasp.matching.prescreen_llm.LLMPreScreener`): the paper's question to any
  OpenAI-compatible chat-completions endpoint over plain HTTP; any failure logs a warning and falls
  back to the offline pre-screener.
* ``"none"`` (:class:`~beltgrasp.matching.prescreen_interface.NoPreScreener`): the whole database (the
  paper's ablation).

This module picks one by name (:func:`make_prescreener`, with its settings :class:`PrescreenConfig`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from beltgrasp.errors import ConfigError
from beltgrasp.matching.prescreen_interface import NoPreScreener, PreScreener
from beltgrasp.matching.prescreen_llm import LLMConfig, LLMPreScreener
from beltgrasp.matching.prescreen_offline import OfflineConfig, OfflinePreScreener
from beltgrasp.objects.database import ObjectDatabase


@dataclass(frozen=True)
class PrescreenConfig:
    """Which pre-screener, and its settings.

    Attributes:
        kind: "offline", "llm" or "none".
        k: candidates per object (the paper asks for 5; 10 keeps match quality near the exhaustive
            limit at about 5x less time, DESIGN.md; 5 keeps the frame-to-motion latency within
            issue 8's 2 s budget, see ``MatchConfig.k``).
        offline: offline pre-screener settings (also the LLM's fallback).
        llm: LLM endpoint settings.
    """

    kind: str = "offline"
    k: int = 5
    offline: OfflineConfig = field(default_factory=OfflineConfig)
    llm: LLMConfig = field(default_factory=LLMConfig)


PRESCREEN_KINDS = ("offline", "llm", "none")


def make_prescreener(
    kind: str, database: ObjectDatabase, config: PrescreenConfig | None = None, *, belt_z_m: float
) -> PreScreener:
    """A pre-screener by name ("offline", "llm" or "none"), for objects standing on a belt at ``belt_z_m``.

    Raises:
        ConfigError: unknown kind.
    """
    config = config or PrescreenConfig()
    if kind == "offline":
        return OfflinePreScreener(database, config.offline, belt_z_m=belt_z_m)
    if kind == "llm":
        offline = OfflinePreScreener(database, config.offline, belt_z_m=belt_z_m)
        return LLMPreScreener(database, config.llm, offline)
    if kind == "none":
        return NoPreScreener(database)
    raise ConfigError(f"unknown pre-screener '{kind}'; choose one of {', '.join(PRESCREEN_KINDS)}")
