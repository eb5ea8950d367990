"""The real cell's dry run on a recording made from the twin: the plan pictures are written, nothing moves."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("pyrealsense2")

from cell_standins import twin_view_frames

from beltgrasp.cli import main
from beltgrasp.errors import ConfigError
from beltgrasp.experiments.real_cell import real_segmenter, run_on_cell
from beltgrasp.experiments.settings import Settings
from beltgrasp.hardware.realsense_recording import write_recording
from beltgrasp.objects import open_database


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("dry") / "global_view.db3"
    write_recording(path, twin_view_frames("P2-C3-A3", 1))
    return path


def _never(host: str, frequency_hz: float):
    raise AssertionError("a dry run must not connect to the UR controller")


def test_a_dry_run_plans_on_the_recording_and_sends_nothing(tmp_path, recording):
    settings = Settings().with_overrides({"real": {"camera": {"recording": str(recording)}}})
    out = tmp_path / "dry"
    record = run_on_cell(settings, open_database("builtin"), out, dry_run=True, ur_connector=_never)
    assert record["error"] is None
    assert record["n_detected"] == 3  # the three objects of P2-C3-A3, segmented from RGB-D alone
    assert sum(1 for m in record["matches"] if m.get("reference")) == 3
    assert record["plan"] is not None and record["plan"]["sequence"]
    # The arm leaves for the local view while it matches: that motion too is checked, not sent.
    assert [m["stage"] for m in record["motions_not_sent"]] == [
        "motion:to_global_view",
        "motion:to_local_view",
    ]
    assert {p.name for p in out.iterdir()} >= {"cycle.json", "global_view.png", "plan.png"}
    for picture in ("global_view.png", "plan.png"):
        assert (out / picture).stat().st_size > 10_000
    assert json.loads((out / "cycle.json").read_text())["dry_run"] is True


def test_the_dry_run_command(tmp_path, recording):
    out = tmp_path / "cli"
    rc = main(["run", "--world", "real", "--dry-run", "--recording", str(recording), "--out", str(out)])
    assert rc == 0
    record = json.loads((out / "cycle.json").read_text())
    assert record["world"] == "real" and record["motions_not_sent"]
    assert (out / "plan.png").is_file()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--world", "real"], "host is empty"),
        (["run", "--dry-run"], "add --world real"),
        (["run", "--world", "real", "--dry-run", "--segmenter", "sim"], "simulator's object ids"),
        (
            ["run", "--world", "real", "--dry-run", "--segmenter", "model:nowhere"],
            "model:<module>:<function>",
        ),
    ],
)
def test_real_cell_command_errors_are_clear(tmp_path, caplog, argv, message):
    rc = main([*argv, "--out", str(tmp_path / "o")])
    assert rc != 0
    assert message in caplog.text


def test_segmenters_for_real_frames():
    settings = Settings()
    assert type(real_segmenter("geometric", settings)).__name__ == "GeometricSegmenter"
    with pytest.raises(ConfigError, match="cannot load"):
        real_segmenter("model:json:no_such_function", settings)
    assert type(real_segmenter("model:json:loads", settings)).__name__ == "ModelSegmenter"
