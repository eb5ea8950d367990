"""SR, ER, averages, crashed episodes and undefined rates on hand-made episode records."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from beltgrasp.experiments.metrics import (
    AVERAGE,
    CLUTTERS,
    PAPER_TABLE1_PERCENT,
    crashed_episodes,
    episode_counts,
    failure_counts,
    format_rate,
    latest_records,
    load_records,
    not_performed_cause,
    not_performed_causes,
    paper_rate,
    stage_times,
    table1_rows,
)
from beltgrasp.experiments.report import counts_markdown, table1_markdown


def rec(
    scenario: str,
    speed: float,
    targets: int,
    outcomes: list[str],
    stages: dict[str, float] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """An episode record as run_episode writes it, from its attempt outcomes."""
    # The paper's definition: every grasp the robot executed (the gripper closed), whatever it held.
    performed_outcomes = {"success", "missed", "collision", "slipped", "dropped_in_transit", "not_in_box"}
    attempts = [{"outcome": o, "performed": o in performed_outcomes} for o in outcomes]
    r = {
        "scenario": scenario,
        "speed_cm_s": speed,
        "seed": 0,
        "targets": targets,
        "performed": sum(a["performed"] for a in attempts),
        "successes": sum(o == "success" for o in outcomes),
        "attempts": attempts,
        "error": None,
        "stage_totals_s": stages or {},
        "prescreen": "offline",
    }
    r.update(extra)
    return r


def crashed(scenario: str, speed: float, targets: int) -> dict[str, Any]:
    return {
        "scenario": scenario,
        "speed_cm_s": speed,
        "seed": 0,
        "targets": targets,
        "crashed": True,
        "error": "Traceback (most recent call last):\n  ...\nRuntimeError: boom",
        "prescreen": "offline",
    }


def cell(rows: list[Any], pattern: str, clutter: str, speed: float) -> Any:
    (row,) = [r for r in rows if (r.pattern, r.clutter, r.speed_cm_s) == (pattern, clutter, speed)]
    return row


RECORDS = [
    rec("P1-C1-A1", 5.5, 2, ["success", "success"]),
    rec("P1-C1-A2", 5.5, 2, ["collision", "no_feasible_grasp_before_belt_end"]),
    rec("P1-C2-A1", 5.5, 2, ["success", "success"]),
    rec("P1-C1-A1", 11.0, 1, ["slipped"]),
    rec("P1-C1-A2", 11, 1, ["success"]),
]


def test_sr_er_per_cell() -> None:
    rows = table1_rows(RECORDS)
    c1 = cell(rows, "P1", "C1", 5.5)
    assert (c1.counts.episodes, c1.counts.targeted, c1.counts.performed, c1.counts.successes) == (2, 4, 3, 2)
    assert c1.sr == pytest.approx(2 / 3)
    assert c1.er == pytest.approx(3 / 4)
    fast = cell(rows, "P1", "C1", 11.0)  # 11 and 11.0 are one speed
    assert fast.counts.episodes == 2
    assert fast.sr == pytest.approx(1 / 2)
    assert fast.er == pytest.approx(1.0)


def test_average_is_mean_of_set_rates_and_pooled_is_kept() -> None:
    avg = cell(table1_rows(RECORDS), "P1", AVERAGE, 5.5)
    # C1: SR 2/3, ER 3/4; C2: SR 1, ER 1
    assert avg.sr == pytest.approx((2 / 3 + 1.0) / 2)
    assert avg.er == pytest.approx((3 / 4 + 1.0) / 2)
    assert avg.pooled_sr == pytest.approx(4 / 5)
    assert avg.pooled_er == pytest.approx(5 / 6)
    assert avg.counts.episodes == 3


def test_rows_are_ordered_speed_pattern_clutter_then_avg() -> None:
    rows = table1_rows([*RECORDS, rec("P2-C3-A1", 5.5, 2, ["success"])])
    keys = [(r.speed_cm_s, r.pattern, r.clutter) for r in rows]
    assert keys == [
        (5.5, "P1", "C1"),
        (5.5, "P1", "C2"),
        (5.5, "P1", "avg"),
        (5.5, "P2", "C3"),
        (5.5, "P2", "avg"),
        (11.0, "P1", "C1"),
        (11.0, "P1", "avg"),
    ]


def test_crashed_episode_is_targeted_with_nothing_performed_and_listed() -> None:
    records = [rec("P3-C1-A1", 5.5, 2, ["success", "success"]), crashed("P3-C1-A2", 5.5, 2)]
    c = cell(table1_rows(records), "P3", "C1", 5.5)
    assert (c.counts.targeted, c.counts.performed, c.counts.successes, c.counts.crashed) == (4, 2, 2, 1)
    assert c.er == pytest.approx(0.5)
    assert c.sr == pytest.approx(1.0)
    listed = crashed_episodes(records)
    assert [x["scenario"] for x in listed] == ["P3-C1-A2"]
    assert listed[0]["error"] == "RuntimeError: boom"
    assert failure_counts(records)[5.5]["crashed"] == 2
    assert episode_counts(crashed("P1-C1-A1", 11.0, 1)).targeted == 1


def test_zero_performed_gives_undefined_sr_shown_as_dash() -> None:
    records = [
        rec("P2-C1-A1", 11.0, 1, ["no_feasible_grasp_before_belt_end"]),
        crashed("P2-C2-A1", 11.0, 1),
    ]
    rows = table1_rows(records)
    c1 = cell(rows, "P2", "C1", 11.0)
    assert c1.sr is None and c1.er == 0.0
    avg = cell(rows, "P2", AVERAGE, 11.0)
    assert avg.sr is None and avg.pooled_sr is None
    assert avg.er == 0.0
    assert format_rate(None) == "–"
    md = table1_markdown(rows)
    sr_line = next(line for line in md.splitlines() if line.startswith("| P2 | SR"))
    assert "– (67%)" in sr_line  # C1 at 11 cm/s: ours undefined, paper 67 %
    assert "0/0" not in md and "nan" not in md.lower()
    assert "–" in counts_markdown(rows)


def test_no_records_gives_empty_table() -> None:
    assert table1_rows([]) == []
    assert stage_times([]) == {}
    assert failure_counts([]) == {}


def test_undefined_set_left_out_of_the_mean() -> None:
    records = [rec("P1-C1-A1", 5.5, 2, ["success", "slipped"]), rec("P1-C2-A1", 5.5, 2, ["unreachable"])]
    avg = cell(table1_rows(records), "P1", AVERAGE, 5.5)
    assert avg.sr == pytest.approx(0.5)  # C2's SR is undefined, not 0
    assert avg.er == pytest.approx((1.0 + 0.0) / 2)


def test_latest_record_wins() -> None:
    rerun = rec("P1-C1-A1", 5.5, 2, ["success", "success"])
    out = latest_records([crashed("P1-C1-A1", 5.5, 2), rec("P1-C1-A2", 5.5, 2, []), rerun])
    assert len(out) == 2
    assert rerun in out
    assert not any(r.get("crashed") for r in out)


def test_failure_counts_per_speed() -> None:
    f = failure_counts(RECORDS)
    assert f[5.5] == {"success": 4, "collision": 1, "no_feasible_grasp_before_belt_end": 1}
    assert f[11.0] == {"slipped": 1, "success": 1}


def _state(
    feasible: int, rejected: str | None = None, blocked: int = 0, moved: bool = True
) -> dict[str, Any]:
    """One of Algorithm 1's future states as the attempt record lists it (``tries``)."""
    return {
        "feasible": feasible,
        "rejected": rejected,
        "blocked": blocked,
        "t_m_s": 0.4 if moved else 0.0,
        "accepted": False,
    }


NO_GRASP = "no_feasible_grasp_before_belt_end"


def test_why_a_target_was_not_performed() -> None:
    executed = {"outcome": "missed", "performed": True, "tries": [_state(3)]}
    assert not_performed_cause(executed) is None
    passed = {
        "outcome": NO_GRASP,
        "performed": False,
        "tries": [],
        "reason": "passed over: can1: no grasp feasible at any future state; can2: no usable grasp (x)",
    }
    assert not_performed_cause(passed) == "passed over: no state feasible"
    passed["reason"] = "passed over: can2: no usable grasp (no feasible grasp: belt_collision 3)"
    assert not_performed_cause(passed) == "passed over: no usable grasp"
    assert not_performed_cause({"outcome": NO_GRASP, "performed": False, "reason": None}) == "not reached"
    assert not_performed_cause({"outcome": "cycle_error", "performed": False}) == "cycle_error"
    # The commonest end over the states with a feasible grasp; the many states after the clutter
    # left the reach (none feasible) do not count.
    states = [_state(5, blocked=5, moved=False)] * 3 + [_state(4, "jaw_off_target")] * 2 + [_state(0)] * 30
    assert not_performed_cause({"outcome": NO_GRASP, "performed": False, "tries": states}) == (
        "every route blocked"
    )
    states = [_state(2, "sweep_hits_neighbour")] * 2 + [_state(2)] + [_state(0)] * 30
    assert not_performed_cause({"outcome": NO_GRASP, "performed": False, "tries": states}) == (
        "rejected at the pregrasp: sweep_hits_neighbour"
    )
    late = {"outcome": NO_GRASP, "performed": False, "tries": [_state(2)] * 4}
    assert not_performed_cause(late) == "too late for the state"
    none = {"outcome": NO_GRASP, "performed": False, "tries": [_state(0)] * 4}
    assert not_performed_cause(none) == "no feasible grasp at any state"


def test_not_performed_causes_per_speed_leave_crashed_episodes_to_the_failure_counts() -> None:
    r = rec("P1-C1-A2", 5.5, 2, ["collision", NO_GRASP])
    r["attempts"][1]["reason"] = "passed over: can1: no grasp feasible at any future state"
    causes = not_performed_causes([r, crashed("P1-C1-A3", 5.5, 2), rec("P1-C1-A1", 11.0, 1, ["success"])])
    assert causes[5.5] == {"passed over: no state feasible": 1}
    assert causes[11.0] == {}


def test_stage_times_median_counts_missing_stage_as_zero() -> None:
    records = [
        rec("P1-C1-A1", 5.5, 2, [], {"match": 2.0, "detect": 1.0}),
        rec("P1-C1-A2", 5.5, 2, [], {"match": 4.0}),
        rec("P1-C1-A3", 5.5, 2, [], {"match": 9.0, "detect": 3.0}),
        crashed("P1-C1-A4", 5.5, 2),
    ]
    (times,) = stage_times(records).values()
    by = {t.stage: t for t in times}
    assert by["match"].median_s == pytest.approx(4.0)
    assert by["match"].mean_s == pytest.approx(5.0)
    assert by["detect"].median_s == pytest.approx(1.0)
    assert by["detect"].episodes_with_stage == 2
    assert [t.stage for t in times] == ["match", "detect"]  # largest median first


def test_paper_averages_are_means_of_clutter_sets() -> None:
    for speed, patterns in PAPER_TABLE1_PERCENT.items():
        for pattern, metrics in patterns.items():
            for metric, values in metrics.items():
                mean = sum(values[:5]) / 5
                assert abs(mean - values[5]) <= 0.5 + 1e-9, (speed, pattern, metric)
    assert paper_rate(5.5, "P1", "SR", "C3") == pytest.approx(0.94)
    assert paper_rate(11, "P3", "ER", AVERAGE) == pytest.approx(0.84)
    assert paper_rate(16.5, "P1", "SR", "C1") is None


def test_table1_markdown_has_the_paper_layout() -> None:
    md = table1_markdown(table1_rows(RECORDS))
    lines = md.splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[:2] == ["Pattern", "Metric"]
    assert header[2:8] == [*(f"{c} @5.5" for c in CLUTTERS), "**Average @5.5 cm/s**"]
    assert header[8:14] == [*(f"{c} @11" for c in CLUTTERS), "**Average @11 cm/s**"]
    assert [ln.split("|")[1:3] for ln in lines[2:4]] == [[" P1 ", " SR "], [" P1 ", " ER "]]
    p1_sr = [c.strip() for c in lines[2].strip("|").split("|")]
    assert p1_sr[2] == "67% (76%)"  # ours (paper), C1 at 5.5 cm/s
    assert p1_sr[3] == "100% (88%)"
    assert p1_sr[4] == "– (94%)"  # no C3 episodes


def test_load_records_tolerates_a_truncated_last_line(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    good = [rec("P1-C1-A1", 5.5, 2, ["success"]), rec("P1-C1-A2", 5.5, 2, [])]
    text = "".join(json.dumps(r) + "\n" for r in good) + json.dumps(good[0])[:25]
    path.write_text(text)
    assert [r["scenario"] for r in load_records(path)] == ["P1-C1-A1", "P1-C1-A2"]
    assert load_records(tmp_path / "missing.jsonl") == []
