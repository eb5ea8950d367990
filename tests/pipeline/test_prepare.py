"""Preparing the database: every part computed once, cached on disk, read back by a fresh process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from beltgrasp.errors import InputDataError
from beltgrasp.experiments.settings import load_settings
from beltgrasp.objects import open_database
from beltgrasp.pipeline.prepare import PARTS, prepare_database
from beltgrasp.robot.gripper import gripper_preset
from ycb_folders import write_ycb_folder

MODELS = ("005_tomato_soup_can", "036_wood_block")
FAST_TOML = """
[pipeline.antipodal]
n_contact_samples = 200
max_grasps = 60
max_sampling_rounds = 1
"""
"""Planner settings that plan a model in well under a second (the grasp cache key includes them)."""


@pytest.fixture
def setup(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path]:
    """(the YCB-layout folder, the fast planner's config file), with a cache of the test's own and
    this process's in-memory caches empty (other tests may have read the same meshes)."""
    from beltgrasp.grasping import cache
    from beltgrasp.matching import features, prescreen_offline, scoring

    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(features, "_MEMORY_FEATURES", {})
    monkeypatch.setattr(prescreen_offline, "_MEMORY_EXTENTS", {})
    monkeypatch.setattr(scoring, "_MEMORY_SCENES", {})
    monkeypatch.setattr(cache, "_MEMORY", {})
    config = tmp_path / "fast.toml"
    config.write_text(FAST_TOML)
    return write_ycb_folder(tmp_path / "ycb", MODELS), config


def _prepare_in_a_fresh_process(database: Path, config: Path) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "beltgrasp", "database", "prepare", "--database", str(database)]
    cmd += ["--config", str(config), "--json"]
    proc = subprocess.run(cmd, env=dict(os.environ), capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return dict(json.loads(proc.stdout))


def test_a_fresh_process_reads_every_part_from_the_cache(setup: tuple[Path, Path], tmp_path: Path) -> None:
    database, config = setup
    first = _prepare_in_a_fresh_process(database, config)
    assert first["n_models"] == 2 and first["failed"] == []
    for m in first["models"]:
        assert set(m["sources"]) == set(PARTS) - {"prescreen_extents"}  # the matcher's extents serve both
        assert set(m["sources"].values()) == {"computed"}, m
        assert m["n_grasps"] > 0
    cache = tmp_path / "cache"
    for sub in ("models", "grasps", "matching_features", "prescreen_extents"):
        assert len(list((cache / sub).glob("*.np*"))) >= 2, sub
    second = _prepare_in_a_fresh_process(database, config)
    for m, before in zip(second["models"], first["models"], strict=True):
        # Only the ray-casting scene lives in memory alone (Open3D's scene is not picklable); it takes ms.
        assert m["sources"] == {**dict.fromkeys(m["sources"], "disk"), "ray_scene": "computed"}, m
        assert m["n_grasps"] == before["n_grasps"]
    assert second["parts"] == {"disk": 10, "computed": 2}


def test_a_second_preparation_in_a_process_finds_everything_in_memory(setup: tuple[Path, Path]) -> None:
    database, config = setup
    settings = load_settings(config)
    gripper = gripper_preset(settings.cell.gripper)
    db = open_database(str(database))
    first = prepare_database(db, settings.pipeline, gripper)
    assert "memory" not in {s for m in first.models for k, s in m.sources.items() if k != "ray_scene"}
    second = prepare_database(db, settings.pipeline, gripper)
    assert second.counts() == {"memory": 12}
    # Another view of the database (a scenario's exclusions) shares the loaded models.
    view = prepare_database(db.without([MODELS[0]]), settings.pipeline, gripper)
    assert [m.model_id for m in view.models] == [MODELS[1]] and view.counts() == {"memory": 6}


def test_a_broken_model_is_reported_and_the_others_prepared(setup: tuple[Path, Path]) -> None:
    database, config = setup
    broken = database / "091_garbage_mesh" / "google_16k"
    broken.mkdir(parents=True)
    (broken / "textured.obj").write_text("this is not\x00 an OBJ file\n")
    settings = load_settings(config)
    prep = prepare_database(str(database), settings.pipeline, gripper_preset(settings.cell.gripper))
    assert prep.failed == ["091_garbage_mesh"]
    (bad,) = [m for m in prep.models if m.error]
    assert "091_garbage_mesh" in bad.error and bad.n_grasps == 0
    assert all(m.n_grasps > 0 for m in prep.models if not m.error)
    assert "could not prepare 091_garbage_mesh" in prep.summary()


def test_an_unknown_model_id_raises(setup: tuple[Path, Path]) -> None:
    database, config = setup
    settings = load_settings(config)
    with pytest.raises(InputDataError, match="036_wood_blok"):
        prepare_database(
            str(database), settings.pipeline, gripper_preset("robotiq_2f140"), model_ids=["036_wood_blok"]
        )


def test_the_settings_decide_the_parts(setup: tuple[Path, Path]) -> None:
    database, config = setup
    base = load_settings(config)
    settings = base.with_overrides(
        {
            "pipeline": {
                "match": {"registration": {"coarse_voxel_m": None}},
                "prescreen": {"offline": {"azimuths": 6}},
            }
        }
    )
    prep = prepare_database(str(database), settings.pipeline, gripper_preset("robotiq_2f140"))
    # One voxel (no coarse features); a pre-screen setting the matcher does not share (its own extents).
    assert set(prep.models[0].sources) == set(PARTS) - {"coarse_features"}
    none = base.with_overrides({"pipeline": {"prescreen": {"kind": "none", "offline": {"azimuths": 6}}}})
    prep = prepare_database(str(database), none.pipeline, gripper_preset("robotiq_2f140"))
    assert "prescreen_extents" not in prep.models[0].sources


@pytest.mark.slow
def test_workers_write_the_disk_caches_for_a_sweep(setup: tuple[Path, Path], tmp_path: Path) -> None:
    database, config = setup
    settings = load_settings(config)
    prep = prepare_database(
        str(database), settings.pipeline, gripper_preset(settings.cell.gripper), workers=2
    )
    assert [m.model_id for m in prep.models] == sorted(MODELS) and not prep.failed
    assert all(m.sources["grasps"] == "computed" for m in prep.models)
    assert len(list((tmp_path / "cache" / "grasps").glob("*.npz"))) == 2
    assert len(list((tmp_path / "cache" / "models").glob("*.npz"))) == 2
