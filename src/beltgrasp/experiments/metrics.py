"""The paper's metrics over episode records: SR, ER (Table 1), failure classes and time per stage.

Definitions (paper, Sec. IV-B): SR = successful grasps / grasps performed, ER = grasps performed /
objects targeted, where a grasp is *performed* when the robot executes it (the gripper closes at a
planned grasp), whatever it then holds. ``closed_on_target`` counts the performed grasps whose jaws
closed on the planned target, a diagnostic of its own. Counts are summed over the episodes of one
(pattern, clutter set, speed) cell.

Averages per (pattern, speed) are given two ways:

- ``mean``: the mean of the per-clutter-set rates (C1-C5), sets whose rate is undefined left out.
  The paper's "Average" column is this (e.g. P2 SR at 11 cm/s: mean(67, 70, 78, 75, 63) = 70.6 → 71 %),
  so the tables use it.
- ``pooled``: the rate of the summed counts over all clutter sets (differs from the mean when sets
  perform different numbers of grasps).

A crashed episode (``crashed: true``, the worker raised) counts as targeted with nothing performed;
its failure class is ``crashed``, once per targeted object. A rate with a zero denominator is
undefined (``None``, shown as "–"), never 0/0.

Records are plain dicts as written by :func:`beltgrasp.experiments.episode.run_episode` plus the sweep's
fields (``prescreen``, ``seed``, ``crashed``, ``wall_s``); this module imports no simulator.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import re
import statistics
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

PAPER_TABLE1_PERCENT: dict[float, dict[str, dict[str, tuple[int, int, int, int, int, int]]]] = {
    5.5: {
        "P1": {"SR": (76, 88, 94, 82, 80, 84), "ER": (85, 80, 95, 85, 75, 84)},
        "P2": {"SR": (88, 89, 82, 78, 93, 86), "ER": (85, 90, 85, 90, 75, 85)},
        "P3": {"SR": (77, 73, 79, 75, 88, 78), "ER": (65, 75, 70, 60, 85, 71)},
    },
    11.0: {
        "P1": {"SR": (67, 80, 80, 78, 70, 75), "ER": (90, 100, 100, 90, 100, 96)},
        "P2": {"SR": (67, 70, 78, 75, 63, 71), "ER": (90, 100, 100, 80, 90, 92)},
        "P3": {"SR": (60, 63, 57, 75, 67, 64), "ER": (100, 80, 70, 80, 90, 84)},
    },
}
"""The paper's Table 1 in percent: speed (cm/s) → pattern → metric → (C1, C2, C3, C4, C5, Average)."""

PAPER_ABLATION_NOTE = (
    "without the LLM pre-screen the paper reports ER below 50 % at 5.5 cm/s and near 0 % at 11 cm/s"
)

CLUTTERS = ("C1", "C2", "C3", "C4", "C5")
AVERAGE = "avg"
CRASHED = "crashed"

_SCENARIO_RE = re.compile(r"^(?:real-)?(P\d+)-(C\d+)-(A\d+)$")

OBJECT_FAMILIES = ("builtin", "real")
"""The scenario families (as :data:`beltgrasp.objects.real_scans.OBJECT_FAMILIES`; this module imports
no simulator): parametric novel objects, ids ``P1-C1-A1``, and scaled real scans, ids ``real-P1-C1-A1``."""

OBJECT_TITLES = {
    "builtin": "Built-in objects (parametric novel objects, built-in database)",
    "real": "Real scans (scaled YCB scans, YCB database)",
}


def speed_key(speed_cm_s: float) -> float:
    """Speeds as dictionary keys: rounded to 1e-3 cm/s so 11 and 11.0 are one speed."""
    return round(float(speed_cm_s), 3)


def speed_label(speed_cm_s: float) -> str:
    """A speed for file names and keys: ``5.5``, ``11``."""
    return f"{speed_key(speed_cm_s):g}"


def default_targets(speed_cm_s: float) -> int:
    """Objects targeted per episode: the paper's two at 5.5 cm/s (or slower), one at faster speeds."""
    return 2 if speed_key(speed_cm_s) <= 5.5 else 1


EXECUTIONS = ("closed", "paper")
"""How grasps are executed: ours, closed loop (look again at the pregrasp, check, retry), and the
paper's (open loop after ``t_2``). Records written before executions existed are the paper's."""

EXECUTION_TITLES = {
    "closed": "Ours: closed-loop execution",
    "paper": "The paper's execution (open loop after t_2)",
}


def execution_of(record: dict[str, Any]) -> str:
    """A record's execution ("paper" for records from before the closed loop existed)."""
    return str(record.get("execution") or "paper")


def episode_key(scenario: str, speed_cm_s: float, prescreen: str, seed: int, execution: str = "paper") -> str:
    """The identity of an episode in a sweep (what resume matches on)."""
    key = f"{scenario}|{speed_label(speed_cm_s)}|{prescreen}|{int(seed)}"
    return key if execution == "paper" else f"{key}|{execution}"


def record_key(record: dict[str, Any]) -> str:
    """:func:`episode_key` of a record (``prescreen`` defaults to "offline", ``seed`` to 0)."""
    return episode_key(
        str(record["scenario"]),
        float(record["speed_cm_s"]),
        str(record.get("prescreen") or "offline"),
        int(record.get("seed") or 0),
        execution_of(record),
    )


def objects_of(record: dict[str, Any]) -> str:
    """A record's object family: "real" for the real-scan ids (``real-P1-C1-A1``), else "builtin"."""
    return "real" if str(record.get("scenario", "")).startswith("real-") else "builtin"


def families_in(records: Iterable[dict[str, Any]]) -> list[str]:
    """The object families the records hold, built-in first."""
    found = {objects_of(r) for r in records}
    return [f for f in OBJECT_FAMILIES if f in found]


def parse_scenario(scenario: str) -> tuple[str, str, str]:
    """(pattern, clutter set, arrangement) of an id like ``P2-C3-A7`` or ``real-P2-C3-A7``; ("?", "?",
    "?") for a file."""
    m = _SCENARIO_RE.match(scenario)
    return (m.group(1), m.group(2), m.group(3)) if m else ("?", "?", "?")


def load_records(path: Path) -> list[dict[str, Any]]:
    """Episode records from a JSON-lines file; a missing file gives [].

    A line that does not parse (the last line of a killed run, cut mid-write) is skipped with a
    warning, so that episode counts as not run.
    """
    if not path.is_file():
        return []
    records = []
    with path.open(encoding="utf-8") as f:
        for n, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                log.warning("%s line %d is not valid JSON (a run killed mid-write?); ignored", path, n)
                continue
            if not isinstance(rec, dict) or "scenario" not in rec or "speed_cm_s" not in rec:
                log.warning("%s line %d is not an episode record; ignored", path, n)
                continue
            records.append(rec)
    return records


def latest_records(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per episode key, the last one written winning (a rerun replaces a crash)."""
    by_key: dict[str, dict[str, Any]] = {}
    for r in records:
        by_key.pop(record_key(r), None)
        by_key[record_key(r)] = r
    return list(by_key.values())


def ratio(numerator: int, denominator: int) -> float | None:
    """numerator / denominator, or None when the denominator is 0."""
    return numerator / denominator if denominator > 0 else None


def format_rate(rate: float | None) -> str:
    """A rate as a whole percentage; "–" when undefined."""
    return "–" if rate is None else f"{100.0 * rate:.0f}%"


@dataclass(frozen=True)
class Counts:
    """Summed counts over some episodes.

    Attributes:
        episodes: episode records (crashed ones included).
        targeted: objects targeted.
        performed: grasps performed: the gripper closed at a planned grasp, whatever it then held
            (the paper's definition).
        successes: objects placed in the box without a drop.
        crashed: episodes whose worker raised.
        closed_on_target: performed grasps whose jaws closed on the planned target (a diagnostic:
            the rest closed on nothing or on a neighbour).
    """

    episodes: int = 0
    targeted: int = 0
    performed: int = 0
    successes: int = 0
    crashed: int = 0
    closed_on_target: int = 0

    def __add__(self, other: Counts) -> Counts:
        return Counts(
            self.episodes + other.episodes,
            self.targeted + other.targeted,
            self.performed + other.performed,
            self.successes + other.successes,
            self.crashed + other.crashed,
            self.closed_on_target + other.closed_on_target,
        )

    @property
    def sr(self) -> float | None:
        """Success rate, None when nothing was performed."""
        return ratio(self.successes, self.performed)

    @property
    def er(self) -> float | None:
        """Execution rate, None when nothing was targeted."""
        return ratio(self.performed, self.targeted)


def episode_counts(record: dict[str, Any]) -> Counts:
    """The counts of one record; a crashed one is targeted with nothing performed."""
    targeted = int(record.get("targets") or 0)
    if record.get("crashed"):
        return Counts(1, targeted, 0, 0, 1)
    performed = int(record.get("performed") or 0)
    successes = int(record.get("successes") or 0)
    on_target = int(record.get("closed_on_target") or 0)
    return Counts(1, targeted, performed, successes, 0, on_target)


@dataclass(frozen=True)
class CellRow:
    """One (pattern, clutter set or average, speed) cell of Table 1.

    Attributes:
        pattern: "P1".."P3".
        clutter: "C1".."C5" or "avg".
        speed_cm_s: belt speed.
        counts: summed counts (over all sets for "avg").
        sr: the cell's SR; for "avg" the mean of the per-set SRs (the paper's convention).
        er: the cell's ER; for "avg" the mean of the per-set ERs.
        execution: how the grasps were executed (:data:`EXECUTIONS`).
        objects: the object family (:data:`OBJECT_FAMILIES`).
    """

    pattern: str
    clutter: str
    speed_cm_s: float
    counts: Counts
    sr: float | None
    er: float | None
    execution: str = "paper"
    objects: str = "builtin"

    @property
    def pooled_sr(self) -> float | None:
        """SR of the summed counts."""
        return self.counts.sr

    @property
    def pooled_er(self) -> float | None:
        """ER of the summed counts."""
        return self.counts.er


def _mean(values: Sequence[float | None]) -> float | None:
    defined = [v for v in values if v is not None]
    return sum(defined) / len(defined) if defined else None


def executions_in(records: Iterable[dict[str, Any]]) -> list[str]:
    """The executions the records hold, ours first."""
    found = {execution_of(r) for r in records}
    return [e for e in EXECUTIONS if e in found] + sorted(found - set(EXECUTIONS))


def table1_rows(records: Iterable[dict[str, Any]]) -> list[CellRow]:
    """Table 1's cells: per object family, execution, speed and pattern, each clutter set present, then
    the average.

    Rows are ordered by object family (built-in first), execution (ours first), speed, pattern,
    clutter set, with the "avg" row last in each (pattern, speed). Records of scenario files (no
    pattern in the id) are left out.
    """
    records = list(records)
    rows: list[CellRow] = []
    for family in families_in(records):
        of_family = [r for r in records if objects_of(r) == family]
        for execution in executions_in(of_family):
            mine = [r for r in of_family if execution_of(r) == execution]
            rows += [
                dataclasses.replace(row, execution=execution, objects=family) for row in _table1_rows(mine)
            ]
    return rows


def _table1_rows(records: Iterable[dict[str, Any]]) -> list[CellRow]:
    cells: dict[tuple[float, str, str], Counts] = {}
    for r in records:
        pattern, clutter, _ = parse_scenario(str(r["scenario"]))
        if pattern == "?":
            continue
        k = (speed_key(r["speed_cm_s"]), pattern, clutter)
        cells[k] = cells.get(k, Counts()) + episode_counts(r)
    rows: list[CellRow] = []
    groups = sorted({(s, p) for s, p, _ in cells}, key=lambda sp: (sp[0], _natural(sp[1])))
    for speed, pattern in groups:
        sets = sorted((c for s, p, c in cells if (s, p) == (speed, pattern)), key=_natural)
        set_rows = [
            CellRow(
                pattern,
                c,
                speed,
                cells[speed, pattern, c],
                cells[speed, pattern, c].sr,
                cells[speed, pattern, c].er,
            )
            for c in sets
        ]
        total = sum((row.counts for row in set_rows), Counts())
        rows.extend(set_rows)
        rows.append(
            CellRow(
                pattern,
                AVERAGE,
                speed,
                total,
                _mean([row.sr for row in set_rows]),
                _mean([row.er for row in set_rows]),
            )
        )
    return rows


def _natural(name: str) -> tuple[str, int]:
    m = re.match(r"^([A-Za-z]*)(\d+)$", name)
    return (m.group(1), int(m.group(2))) if m else (name, 0)


def failure_counts(records: Iterable[dict[str, Any]]) -> dict[float, Counter[str]]:
    """Attempt outcomes per speed (``success`` included); a crashed episode adds ``crashed`` per target."""
    out: dict[float, Counter[str]] = {}
    for r in records:
        c = out.setdefault(speed_key(r["speed_cm_s"]), Counter())
        if r.get("crashed"):
            c[CRASHED] += max(1, int(r.get("targets") or 0))
            continue
        for a in r.get("attempts") or []:
            c[str(a.get("outcome") or "unknown")] += 1
    return out


def not_performed_cause(attempt: dict[str, Any]) -> str | None:
    """Why a targeted object got no executed grasp, from its record; None when one was executed.

    A target the plan ran out for is "passed over" (every object left had no usable grasp, or none
    feasible at any future state). Otherwise the commonest end of Algorithm 1's future states: a
    grasp rejected at the pregrasp (by the check's reason), every route to a pregrasp blocked, or the
    move too late for the state's time condition, over the states that had a feasible grasp ("no
    feasible grasp at any state" when none had).
    """
    if attempt.get("performed", True):
        return None
    outcome = str(attempt.get("outcome") or "unknown")
    tries = attempt.get("tries") or []
    if not tries:
        if outcome != "no_feasible_grasp_before_belt_end":
            return outcome
        reason = str(attempt.get("reason") or "")
        if not reason.startswith("passed over"):
            return "not reached"
        if "no grasp feasible at any future state" in reason:
            return "passed over: no state feasible"
        return "passed over: no usable grasp"
    # The states after the clutter has left the reach (none feasible) would outnumber the rest.
    live = [t for t in tries if t.get("feasible")]
    if not live:
        return "no feasible grasp at any state"
    ends: Counter[str] = Counter()
    for t in live:
        if t.get("rejected") == "too_late_to_move":
            ends["too late for the state"] += 1
        elif t.get("rejected"):
            ends[f"rejected at the pregrasp: {t['rejected']}"] += 1
        elif t.get("blocked") and not t.get("t_m_s"):
            ends["every route blocked"] += 1
        elif not t.get("accepted"):
            ends["too late for the state"] += 1
    return ends.most_common(1)[0][0] if ends else outcome


def not_performed_causes(records: Iterable[dict[str, Any]]) -> dict[float, Counter[str]]:
    """Per speed, the targets with no executed grasp by :func:`not_performed_cause` (crashed
    episodes left out: :func:`failure_counts` counts them)."""
    out: dict[float, Counter[str]] = {}
    for r in records:
        c = out.setdefault(speed_key(r["speed_cm_s"]), Counter())
        if r.get("crashed"):
            continue
        for a in r.get("attempts") or []:
            cause = not_performed_cause(a)
            if cause is not None:
                c[cause] += 1
    return out


@dataclass(frozen=True)
class StageTime:
    """World seconds charged to one stage, over the episodes of a group.

    Attributes:
        stage: the clock's stage name.
        median_s: median over episodes (an episode without the stage counts 0 s).
        mean_s: mean over episodes, same convention.
        max_s: the largest per-episode total.
        episodes_with_stage: episodes in which the stage was charged at all.
    """

    stage: str
    median_s: float
    mean_s: float
    max_s: float
    episodes_with_stage: int


def stage_times(records: Iterable[dict[str, Any]]) -> dict[float, list[StageTime]]:
    """Per speed, world seconds per stage (from ``stage_totals_s``), largest median first.

    Crashed episodes have no clock and are left out.
    """
    groups: dict[float, list[dict[str, float]]] = {}
    for r in records:
        if r.get("crashed") or not isinstance(r.get("stage_totals_s"), dict):
            continue
        groups.setdefault(speed_key(r["speed_cm_s"]), []).append(
            {str(k): float(v) for k, v in r["stage_totals_s"].items()}
        )
    out: dict[float, list[StageTime]] = {}
    for speed, totals in sorted(groups.items()):
        stages = sorted({s for t in totals for s in t})
        rows = []
        for s in stages:
            values = [t.get(s, 0.0) for t in totals]
            rows.append(
                StageTime(
                    s,
                    statistics.median(values),
                    statistics.fmean(values),
                    max(values),
                    sum(1 for t in totals if s in t),
                )
            )
        out[speed] = sorted(rows, key=lambda st: (-st.median_s, st.stage))
    return out


def crashed_episodes(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The crashed records: key, scenario, speed and the first line of the error."""
    out = []
    for r in records:
        if r.get("crashed"):
            err = str(r.get("error") or "")
            last = [ln for ln in err.strip().splitlines() if ln.strip()]
            out.append(
                {
                    "key": record_key(r),
                    "scenario": r["scenario"],
                    "speed_cm_s": r["speed_cm_s"],
                    "error": last[-1] if last else "",
                }
            )
    return out


def paper_rate(speed_cm_s: float, pattern: str, metric: str, clutter: str) -> float | None:
    """The paper's rate (0-1) for a cell, None when the paper has no such cell."""
    table = PAPER_TABLE1_PERCENT.get(speed_key(speed_cm_s), {}).get(pattern, {}).get(metric)
    if table is None:
        return None
    index = 5 if clutter == AVERAGE else (CLUTTERS.index(clutter) if clutter in CLUTTERS else None)
    return None if index is None else table[index] / 100.0
