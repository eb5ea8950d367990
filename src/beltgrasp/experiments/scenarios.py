"""Scenarios in the twin: arranged on the configured cell's belt and settled by its physics."""

from __future__ import annotations

from pathlib import Path

from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.scenarios import Scenario
from beltgrasp.objects.scenarios import load_scenario as arrange_scenario
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.settling import settle_scenario


def load_scenario(
    spec: str | Path,
    workcell: WorkcellConfig | None = None,
    settle: bool = True,
    database: ObjectDatabase | None = None,
) -> Scenario:
    """A scenario by id ("P1-C1-A1", "real-P1-C1-A1") or scenario file, on ``workcell``'s belt, at rest
    by default.

    Args:
        database: the database the episode matches against; the real-scan family takes its scans
            from it (None: the YCB folder beside the checkout).

    Raises:
        InputDataError: an unknown id, a bad scenario file, or a real-scan scenario with no YCB folder
            (the message says which and why).
    """
    workcell = workcell or WorkcellConfig()
    settler = (lambda s: settle_scenario(s, workcell)) if settle else None
    return arrange_scenario(spec, workcell.cell.belt, settler, database)
