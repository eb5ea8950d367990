"""``beltgrasp experiment soak``: the plan, the journal cut and resumed, and a real 20-episode soak."""

from __future__ import annotations

import dataclasses
import json
import logging
from collections import Counter
from pathlib import Path

import pytest
from sweep_fakes import fake_episode

from beltgrasp.errors import ConfigError
from beltgrasp.experiments.faults import FAULTS
from beltgrasp.experiments.metrics import record_key
from beltgrasp.experiments.report import EPISODES_FILE
from beltgrasp.experiments.soak import EPISODE_FAULTS, SoakConfig, parse_faults, plan_soak, run_soak
from beltgrasp.experiments.soak_summary import SOAK_FILE

QUICK = {"prepare": False, "render": False, "progress": False}


def test_the_plan_deals_every_fault_its_share_and_is_the_same_on_resume(tmp_path: Path) -> None:
    config = SoakConfig(episodes=40, faults=FAULTS, workers=1)
    plan = plan_soak(config, tmp_path)
    counts = Counter(f for _, f in plan)
    assert set(counts) == set(EPISODE_FAULTS)  # journal_cut acts between segments, not in episodes
    assert max(counts.values()) - min(counts.values()) <= 1
    assert len({t.key for t, _ in plan}) == 40 and len({t.seed for t, _ in plan}) == 40
    # The first episodes of a longer soak are the shorter soak's: a soak can be cut short and summed.
    longer = plan_soak(SoakConfig(episodes=100, faults=FAULTS, workers=1), tmp_path)
    assert [(t.key, f) for t, f in longer[:40]] == [(t.key, f) for t, f in plan]
    kill = next(t for t, f in plan if f == "worker_kill")
    assert (
        Path(kill.config_overrides["faults"]["worker_kill_marker"]).parent == (tmp_path / "kills").resolve()
    )


def test_bad_soak_settings_say_what_to_use() -> None:
    with pytest.raises(ConfigError, match="unknown fault"):
        SoakConfig(episodes=5, faults=("frame_dorp",))
    with pytest.raises(ConfigError, match="episodes"):
        SoakConfig(episodes=0)
    with pytest.raises(ConfigError, match=r"faults\.frame_drop_p"):
        SoakConfig(episodes=1, config_overrides={"faults": {"frame_drop_p": 2.0}})
    assert parse_faults("all") == FAULTS
    assert parse_faults("llm, slide,llm") == ("llm", "slide")


def test_a_journal_cut_after_each_segment_is_dropped_and_its_episode_run_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = SoakConfig(episodes=7, faults=("none", "journal_cut"), workers=1, segment=3)
    with caplog.at_level(logging.WARNING):
        result = run_soak(tmp_path, config, episode_fn=fake_episode, **QUICK)
    journal = result.summary["journal"]
    assert journal["cuts"] >= 2 and journal["missing"] == 0 and journal["duplicated"] == 0
    assert "dropped a cut-short last line" in caplog.text
    lines = (tmp_path / EPISODES_FILE).read_bytes().splitlines()
    keys = Counter(record_key(json.loads(line)) for line in lines)
    assert len(keys) == 7 and set(keys.values()) == {1}
    assert json.loads((tmp_path / SOAK_FILE).read_text())["faults"]["none"]["episodes"] == 7
    # Resumed when done: nothing runs again, nothing is cut, nothing is written twice.
    again = run_soak(tmp_path, config, episode_fn=fake_episode, **QUICK)
    assert again.summary["this_run"]["episodes"] == 0 and again.summary["journal"]["duplicated"] == 0
    # The runs are summed: the cuts and episodes of the first run are still counted.
    assert again.summary["journal"]["cuts"] == journal["cuts"] and again.summary["runs"] == 2
    assert (tmp_path / EPISODES_FILE).read_bytes().splitlines() == lines


@pytest.mark.parametrize(
    "episodes",
    # Each of the 10 episode faults once in CI (the longest test there: 20 took 777 s of a 39-minute
    # CI beside sweeps); twice with -m slow.
    [10, pytest.param(20, marks=pytest.mark.slow)],
)
def test_a_soak_of_real_episodes_with_every_fault(tmp_path: Path, episodes: int) -> None:
    config = SoakConfig(
        episodes=episodes,
        faults=FAULTS,
        workers=2,
        segment=episodes // 2,
        config_overrides={"clock": {"time_measure": "process"}, "episode": {"record_video": False}},
    )
    summary = run_soak(tmp_path, config, progress=False).summary
    journal = summary["journal"]
    assert summary["crashed"] == 0, summary
    assert journal["records"] == episodes and journal["missing"] == 0 and journal["duplicated"] == 0
    assert journal["cuts"] >= 1
    faults = summary["faults"]
    assert set(faults) == set(EPISODE_FAULTS)
    for name, s in faults.items():
        assert s["unclassified_attempts"] == 0 and s["crashed"] == 0, (name, s)
    # These fire in every episode that has them; the others by chance per object, or at a time the
    # episode may end before.
    for name in ("frame_drop", "frame_late", "depth_patches", "llm", "worker_kill"):
        assert faults[name]["injections"].get(name, 0) >= 1, (name, faults[name])
    assert "<h2>Faults</h2>" in (tmp_path / "report.html").read_text() and (tmp_path / "faults.png").is_file()


def test_a_crashed_episode_is_run_again_with_retry_crashed_and_counted_once(tmp_path: Path) -> None:
    from sweep_fakes import raising_episode

    # raising_episode raises on P2-C1-A2: find a soak whose plan holds it.
    config = next(
        c
        for c in (SoakConfig(episodes=12, faults=("none",), workers=1, seed=s) for s in range(200))
        if any(t.scenario == "P2-C1-A2" for t, _ in plan_soak(c, tmp_path))
    )
    first = run_soak(tmp_path, config, episode_fn=raising_episode, **QUICK).summary
    assert first["crashed"] >= 1
    again = run_soak(
        tmp_path, dataclasses.replace(config, retry_crashed=True), episode_fn=fake_episode, **QUICK
    ).summary
    assert again["crashed"] == 0 and again["journal"]["duplicated"] == 0
    assert again["journal"]["retried_crashes"] == first["crashed"] and again["journal"]["records"] == 12
