"""The sweep with tiny episode functions in real spawned workers: planning, resume, grasps, outputs."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
from pathlib import Path
from typing import Any

import pytest
from sweep_fakes import (
    QUIET,
    SMALL,
    cache_probe_episode,
    fake_episode,
    raising_episode,
)

from beltgrasp.errors import ConfigError, MissingDependencyError
from beltgrasp.experiments.journal import Journal
from beltgrasp.experiments.metrics import (
    default_targets,
    episode_key,
    latest_records,
    load_records,
    table1_rows,
)
from beltgrasp.experiments.pool import THREAD_ENV_VARS, episode_config
from beltgrasp.experiments.report import CSV_COLUMNS, render_report
from beltgrasp.experiments.sweep import plan_episodes, prepare_sweep_database, run_sweep
from beltgrasp.experiments.sweep_config import SweepConfig
from ycb_folders import write_ycb_folder

CONFIG = SweepConfig(**SMALL, workers=2)
"""8 episodes on two workers."""


def keys_in(path: Path) -> list[str]:
    return [r["key"] for r in load_records(path)]


def old_record(scenario: str, speed_cm_s: float, **extra: Any) -> dict[str, Any]:
    """A finished record as an earlier run of the sweep wrote it."""
    return {
        "key": episode_key(scenario, speed_cm_s, "offline", 0),
        "scenario": scenario,
        "speed_cm_s": speed_cm_s,
        "seed": 0,
        "prescreen": "offline",
        "targets": default_targets(speed_cm_s),
        "performed": 0,
        "successes": 0,
        "attempts": [],
        "from_before": True,
        **extra,
    }


# ---------------------------------------------------------------------------------------------- parsing


def test_plan_is_speed_major_and_targets_follow_the_paper() -> None:
    plan = plan_episodes(CONFIG)
    assert len(plan) == 8 == CONFIG.episodes
    assert [s for _, s, _ in plan] == [5.5] * 4 + [11.0] * 4
    assert plan[0] == ("P1-C1-A1", 5.5, "paper")
    assert (default_targets(5.5), default_targets(11.0), default_targets(33.0)) == (2, 1, 1)
    assert (CONFIG.targets_at(5.5), SweepConfig(targets=3).targets_at(5.5)) == (2, 3)


def test_executions_run_side_by_side_and_resume_separately(tmp_path: Path) -> None:
    both = SweepConfig(**{**SMALL, "executions": ("closed", "paper")})
    plan = plan_episodes(both)
    assert len(plan) == 16 == both.episodes
    assert plan[:2] == [("P1-C1-A1", 5.5, "closed"), ("P1-C1-A1", 5.5, "paper")]
    run_sweep(tmp_path, SweepConfig(**SMALL), episode_fn=fake_episode, **QUIET)  # the paper's first
    result = run_sweep(tmp_path, both, episode_fn=fake_episode, **QUIET)
    assert (result.skipped, result.finished) == (8, 8)  # only the closed-loop episodes were run
    records = load_records(tmp_path / "episodes.jsonl")
    assert sorted({r["execution"] for r in records}) == ["closed", "paper"]
    assert len({r["key"] for r in records}) == 16
    rows = table1_rows(records)
    assert {r.execution for r in rows} == {"closed", "paper"}


def test_mixed_prescreen_folder_is_refused(tmp_path: Path) -> None:
    with Journal(tmp_path / "episodes.jsonl") as j:
        j.append({"scenario": "P1-C1-A1", "speed_cm_s": 5.5, "seed": 0, "prescreen": "offline", "targets": 2})
    with pytest.raises(ConfigError, match="pre-screen"):
        run_sweep(tmp_path, SweepConfig(**SMALL, prescreen="none"), episode_fn=fake_episode, **QUIET)


def test_resume_runs_only_the_rest_and_reruns_a_truncated_line(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    plan = plan_episodes(CONFIG)
    finished = plan[:3]
    lines = [json.dumps(old_record(s, v)) for s, v, _ in finished]
    killed = json.dumps({"key": episode_key(*plan[3][:2], "offline", 0), "scenario": plan[3][0]})[:30]
    path.write_text("\n".join(lines) + "\n" + killed)

    result = run_sweep(tmp_path, CONFIG, episode_fn=fake_episode, **QUIET)

    assert (result.planned, result.skipped, result.finished, result.crashed) == (8, 3, 5, 0)
    records = load_records(path)
    assert len(records) == 8  # the partial line is gone, not glued to the next record
    assert [r["key"] for r in records if r.get("from_before")] == [
        episode_key(s, v, "offline", 0) for s, v, _ in finished
    ]
    new = [r for r in records if not r.get("from_before")]
    assert sorted(r["key"] for r in new) == sorted(episode_key(s, v, "offline", 0) for s, v, _ in plan[3:])
    assert all(r["worker_pid"] != os.getpid() for r in new)
    for r in new:  # the workers were pinned to one thread per numeric library and EGL
        assert r["env"] == dict.fromkeys(THREAD_ENV_VARS, "1") | {
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")
        }
        assert r["out_dir"].startswith("episodes/") and r["crashed"] is False

    again = run_sweep(tmp_path, CONFIG, episode_fn=fake_episode, **QUIET)
    assert (again.skipped, again.finished) == (8, 0)
    assert len(load_records(path)) == 8
    runs = json.loads((tmp_path / "sweep.json").read_text())["runs"]
    assert [r["finished"] for r in runs] == [5, 0]
    assert runs[0]["workers"] == 2 and runs[0]["speeds_cm_s"] == [5.5, 11.0]


def test_a_raising_episode_is_recorded_as_crashed_and_the_sweep_goes_on(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    config = SweepConfig(**SMALL, workers=2, videos=2)
    result = run_sweep(tmp_path, config, episode_fn=raising_episode, **QUIET)
    records = load_records(path)
    assert (result.finished, result.crashed, len(records)) == (8, 2, 8)
    bad = [r for r in records if r["crashed"]]
    assert {r["scenario"] for r in bad} == {"P2-C1-A2"}
    assert all("RuntimeError: planner exploded on P2-C1-A2" in r["error"] for r in bad)
    assert all("Traceback" in r["error"] for r in bad)
    assert all(r["targets"] == default_targets(r["speed_cm_s"]) and r["performed"] == 0 for r in bad)
    by_key = {r["key"]: r for r in records}
    assert by_key[episode_key("P1-C1-A1", 5.5, "offline", 0)]["video"] is True  # first two of the list
    assert by_key[episode_key("P1-C1-A2", 5.5, "offline", 0)]["video"] is True
    assert sum(r["video"] for r in records) == 2

    # a resume keeps crashed records unless asked to retry them: nothing is appended
    assert run_sweep(tmp_path, config, episode_fn=fake_episode, **QUIET).finished == 0
    assert len(load_records(path)) == 8
    retry = SweepConfig(**SMALL, workers=2, videos=2, retry_crashed=True)
    retried = run_sweep(tmp_path, retry, episode_fn=fake_episode, **QUIET)
    assert (retried.finished, retried.crashed) == (2, 0)
    # the retries are appended once each and win, as the report reads the journal
    assert len(keys_in(path)) == 10 and len(set(keys_in(path))) == 8
    latest = latest_records(load_records(path))
    assert len(latest) == 8 and not any(r["crashed"] for r in latest)
    # with nothing crashed left, a retrying resume appends nothing
    assert run_sweep(tmp_path, retry, episode_fn=fake_episode, **QUIET).finished == 0
    assert len(keys_in(path)) == 10


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="ray is installed")
def test_ray_address_without_ray_is_a_missing_dependency(tmp_path: Path) -> None:
    with pytest.raises(MissingDependencyError, match=r"beltgrasp\[ray\]"):
        run_sweep(tmp_path, SweepConfig(**SMALL, ray_address="auto"), episode_fn=fake_episode, **QUIET)


# ---------------------------------------------------------------------------------------------- grasps

FAST_GRASPS = {
    "pipeline": {"antipodal": {"n_contact_samples": 200, "max_grasps": 60, "max_sampling_rounds": 1}}
}
"""Planner settings that plan a model in well under a second (the cache key includes them)."""

TWO_MODELS = ("005_tomato_soup_can", "036_wood_block")


def test_the_workers_find_every_model_s_grasps_in_the_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(cache))
    database = write_ycb_folder(tmp_path / "ycb", TWO_MODELS)
    config = SweepConfig(
        speeds_cm_s=(11.0,),
        patterns=("P1",),
        clutters=("C1",),
        arrangements=("A1", "A2"),
        workers=1,
        database=str(database),
        config_overrides=FAST_GRASPS,
    )
    unprepared = tmp_path / "unprepared"  # the probe's control: without preparation nothing is cached
    run_sweep(unprepared, config, episode_fn=cache_probe_episode, **QUIET)
    for r in load_records(unprepared / "episodes.jsonl"):
        assert r["cached"] == dict.fromkeys(TWO_MODELS, False)

    result = run_sweep(
        tmp_path / "sweep", config, episode_fn=cache_probe_episode, render=False, progress=False
    )
    records = load_records(tmp_path / "sweep" / "episodes.jsonl")
    assert result.finished == 2 and not any(r["crashed"] for r in records)
    for r in records:  # looked up in the worker with the episodes' own gripper and planner settings
        assert r["cache_dir"] == str(cache)
        assert r["cached"] == dict.fromkeys(TWO_MODELS, True)


def test_prepare_computes_each_model_once_then_loads_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from beltgrasp.grasping.cache import cache_path
    from beltgrasp.objects import open_database
    from beltgrasp.robot.gripper import gripper_preset

    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    database = write_ycb_folder(tmp_path / "ycb", TWO_MODELS)
    config = SweepConfig(database=str(database), config_overrides=FAST_GRASPS)
    (first,) = prepare_sweep_database(config, workers=1, progress=False)
    assert [m.model_id for m in first.models] == sorted(TWO_MODELS) and not first.failed
    assert all(m.sources["grasps"] == "computed" and m.n_grasps > 0 for m in first.models)
    assert all(m.sources["model"] == "computed" for m in first.models)
    cfg = episode_config(config.config_overrides, config.prescreen)
    gripper = gripper_preset(cfg.cell.gripper)
    for model in open_database(str(database)):  # a new database object: its models read from disk
        assert cache_path(model, gripper, cfg.pipeline.antipodal).is_file()
    (second,) = prepare_sweep_database(config, workers=1, progress=False)
    assert "computed" not in second.counts()


# ---------------------------------------------------------------------------------------------- outputs


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    run_sweep(out, CONFIG, episode_fn=raising_episode, **QUIET)
    video = out / "episodes" / "P1-C1-A1_5.5" / "episode.mp4"
    video.parent.mkdir(parents=True)
    video.write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"\x00" * 64)  # a stand-in; only embedded
    render_report(out)
    return out


def test_table1_csv_columns_and_rows(rendered: Path) -> None:
    with (rendered / "table1.csv").open() as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    assert tuple(header) == CSV_COLUMNS
    assert header == [
        "execution",
        "pattern",
        "clutter",
        "speed_cm_s",
        "episodes",
        "targeted",
        "performed",
        "successes",
        "closed_on_target",
        "SR",
        "ER",
        "objects",
    ]
    assert {r[0] for r in rows} == {"paper"}
    assert {r[-1] for r in rows} == {"builtin"}
    keyed = {(r[1], r[2], r[3]): r[1:-1] for r in rows}
    assert set(keyed) == {(p, c, s) for p in ("P1", "P2") for c in ("C1", "avg") for s in ("5.5", "11")}
    # P1 C1 at 5.5: A1 two successes, A2 two targets with no grasp executed: SR 1, ER 0.5
    assert keyed["P1", "C1", "5.5"][3:] == ["2", "4", "2", "2", "2", "1.0000", "0.5000"]
    # P2 C1 at 11: A1 one success, A2 crashed (targeted, not performed)
    assert keyed["P2", "C1", "11"][3:] == ["2", "2", "1", "1", "1", "1.0000", "0.5000"]


def test_table1_md_and_plots_written(rendered: Path) -> None:
    md = (rendered / "table1.md").read_text()
    assert "| P1 | SR |" in md and "| P3 |" not in md
    assert "Average @5.5 cm/s" in md and "Average @11 cm/s" in md
    assert "Crashed episodes" in md and "P2-C1-A2" in md
    for name in ("sr_er.png", "failures.png", "stage_times.png"):
        assert (rendered / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_html_is_self_contained(rendered: Path) -> None:
    page = (rendered / "report.html").read_text()
    assert "http://" not in page and "https://" not in page and "file://" not in page
    sources = re.findall(r'src="([^"]*)"', page)
    assert sum(s.startswith("data:image/png;base64,") for s in sources) == 3
    assert any(s.startswith("data:video/mp4;base64,") for s in sources)
    assert all(s.startswith("data:") or not re.match(r"^[a-z]+:|/", s) for s in sources)
    assert "<table>" in page and "Crashed episodes" in page


@pytest.mark.slow
def test_one_real_episode_through_the_sweep(tmp_path: Path) -> None:
    """A real episode (1-4 min): the default episode function in a spawned worker, then the report."""
    config = SweepConfig(
        speeds_cm_s=(11.0,), patterns=("P1",), clutters=("C1",), arrangements=("A1",), workers=1, videos=0
    )
    result = run_sweep(tmp_path, config, progress=False)
    (record,) = load_records(tmp_path / "episodes.jsonl")
    assert result.finished == 1
    assert record["crashed"] is False, record.get("error")
    assert record["targets"] == 1 and len(record["attempts"]) >= 1
    assert record["stage_totals_s"] and record["wall_s"] > 0
    assert (tmp_path / "episodes" / "P1-C1-A1_11_closed" / "episode.json").is_file()
    assert (tmp_path / "report.html").is_file()


# ------------------------------------------------------------------------------------- object families


def test_both_families_run_in_one_sweep_each_against_its_database(tmp_path: Path) -> None:
    folder = write_ycb_folder(tmp_path / "ycb", ("002_master_chef_can", "003_cracker_box"))
    config = SweepConfig(
        **{**SMALL, "patterns": ("P1",)},
        workers=1,
        objects=("builtin", "real"),
        databases={"real": str(folder)},
    )
    plan = plan_episodes(config)
    assert len(plan) == 8 == config.episodes
    assert [s for s, _, _ in plan[:2]] == ["P1-C1-A1", "real-P1-C1-A1"]
    result = run_sweep(tmp_path / "out", config, episode_fn=fake_episode, progress=False, prepare=False)
    assert (result.planned, result.finished) == (8, 8)
    records = load_records(tmp_path / "out" / "episodes.jsonl")
    databases = {r["scenario"].startswith("real-"): r["database"] for r in records}
    assert databases == {False: "builtin", True: str(folder)}
    rows = table1_rows(records)
    assert {r.objects for r in rows} == {"builtin", "real"}
    html = (tmp_path / "out" / "report.html").read_text()
    assert "side by side" in html and "Real scans (scaled YCB scans, YCB database)" in html
    md = (tmp_path / "out" / "table1.md").read_text()
    assert "| closed | 5.5 | P1 | SR |" not in md  # the executions here are the paper's
    assert "| paper | 5.5 | P1 | SR | 100% | 100% | +0 |" in md


def test_real_family_without_a_ycb_folder_is_skipped_with_its_reason(tmp_path: Path) -> None:
    config = SweepConfig(
        **SMALL, workers=1, objects=("builtin", "real"), databases={"real": str(tmp_path / "missing")}
    )
    result = run_sweep(tmp_path / "out", config, episode_fn=fake_episode, **QUIET)
    assert (result.planned, result.finished) == (16, 8)  # the built-in half ran
    assert all(
        not r["scenario"].startswith("real-") for r in load_records(tmp_path / "out" / "episodes.jsonl")
    )
    run = json.loads((tmp_path / "out" / "sweep.json").read_text())["runs"][-1]
    assert set(run["skipped_reasons"]) == {"real:P1-C1", "real:P2-C1"}
    assert all("needs a YCB folder" in r and "missing" in r for r in run["skipped_reasons"].values())
    builtin_db = SweepConfig(**SMALL, objects=("real",), databases={"real": "builtin"})
    result = run_sweep(tmp_path / "out2", builtin_db, episode_fn=fake_episode, **QUIET)
    assert result.finished == 0
    run = json.loads((tmp_path / "out2" / "sweep.json").read_text())["runs"][-1]
    assert "has none" in run["skipped_reasons"]["real:P1-C1"]


def test_real_clutter_sets_whose_categories_the_folder_lacks_are_skipped(tmp_path: Path) -> None:
    from beltgrasp.experiments.sweep import unavailable

    folder = write_ycb_folder(tmp_path / "ycb", ("002_master_chef_can", "003_cracker_box"))  # can, box
    config = SweepConfig(
        patterns=("P1", "P2"), clutters=("C1", "C2"), objects=("real",), databases={"real": str(folder)}
    )
    skipped = unavailable(config)
    # P1-C1 three cans, P1-C2 three boxes can run; P2-C1 needs a bottle, P2-C2 a cup and a fruit.
    assert set(skipped) == {"real:P2-C1", "real:P2-C2"}
    assert "bottle" in skipped["real:P2-C1"] and "cup, fruit" in skipped["real:P2-C2"]
