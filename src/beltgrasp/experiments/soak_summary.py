"""A soak's summary (``soak.json``): per fault, how many episodes, what came of their attempts, crashes.

Read by ``beltgrasp experiment soak`` at its end and by the report (a "Faults" section in
``report.html`` when the folder holds a ``soak.json``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from beltgrasp.experiments.metrics import format_rate, ratio

SOAK_FILE = "soak.json"

NO_FAULT = "none"
"""The label of a soak episode with no fault injected."""


def _attempt_outcomes(record: dict[str, Any]) -> list[str | None]:
    return [a.get("outcome") for a in record.get("attempts") or []]


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per fault label (``record["fault"]``): episodes, crashes, counts, SR/ER, outcome classes, injections.

    An attempt without an outcome is counted under ``unclassified`` (a soak must have none).
    """
    by_fault: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_fault.setdefault(str(r.get("fault") or NO_FAULT), []).append(r)
    out: dict[str, Any] = {}
    for fault in sorted(by_fault):
        recs = by_fault[fault]
        outcomes: Counter[str] = Counter()
        injections: Counter[str] = Counter()
        unclassified = 0
        for r in recs:
            for o in _attempt_outcomes(r):
                if o:
                    outcomes[o] += 1
                else:
                    unclassified += 1
            injections.update((r.get("faults") or {}).get("counts") or {})
        targets = sum(int(r.get("targets") or 0) for r in recs)
        performed = sum(int(r.get("performed") or 0) for r in recs if not r.get("crashed"))
        successes = sum(int(r.get("successes") or 0) for r in recs if not r.get("crashed"))
        out[fault] = {
            "episodes": len(recs),
            "crashed": sum(1 for r in recs if r.get("crashed")),
            "cycle_errors": sum(1 for r in recs if r.get("error") and not r.get("crashed")),
            "targets": targets,
            "performed": performed,
            "successes": successes,
            "sr": ratio(successes, performed),
            "er": ratio(performed, targets),
            "outcomes": dict(sorted(outcomes.items())),
            "unclassified_attempts": unclassified,
            "injections": dict(sorted(injections.items())),
        }
    return out


def soak_markdown(summary: dict[str, Any]) -> str:
    """The per-fault table of a soak's summary, with its integrity line."""
    lines = [
        "| fault | episodes | crashed | cycle errors | performed / targets | SR | ER | outcomes "
        "| injections |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for fault, s in summary.get("faults", {}).items():
        outcomes = ", ".join(f"{k} {v}" for k, v in s["outcomes"].items()) or "–"
        injections = ", ".join(f"{k} {v}" for k, v in s["injections"].items()) or "–"
        lines.append(
            f"| {fault} | {s['episodes']} | {s['crashed']} | {s['cycle_errors']} | "
            f"{s['performed']} / {s['targets']} | {format_rate(s['sr'])} | {format_rate(s['er'])} | "
            f"{outcomes} | {injections} |"
        )
    j = summary.get("journal", {})
    if j:
        lines.append("")
        lines.append(
            f"Journal: {j.get('planned')} planned, {j.get('records')} records, {j.get('missing')} missing, "
            f"{j.get('duplicated')} duplicated; {j.get('cuts')} last lines cut short and run again. "
            f"{summary.get('episodes_run', 0)} episodes run in {summary.get('wall_s', 0.0) / 60.0:.1f} min "
            f"over {summary.get('runs', 1)} run(s): {summary.get('episodes_per_hour') or 0:.0f} episodes "
            "per hour."
        )
    return "\n".join(lines)
