"""The grasp cache: reused on a second run, invalidated by a changed mesh, gripper or setting."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh

from beltgrasp.grasping import cache as cache_mod
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.cache import cache_key, cache_root, load_cached, load_or_plan
from beltgrasp.objects.model import ObjectModel
from beltgrasp.robot.gripper import ROBOTIQ_2F85, ROBOTIQ_2F140

FAST = AntipodalConfig(n_contact_samples=200, max_grasps=120, max_sampling_rounds=1)


def _box_model(size_m: tuple[float, float, float], model_id: str = "box") -> ObjectModel:
    mesh = trimesh.creation.box(size_m)
    mesh.apply_translation([0.0, 0.0, size_m[2] / 2.0])
    return ObjectModel(model_id, model_id, "box", mesh, (mesh,), 0.3)


def test_second_run_plans_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    model = _box_model((0.05, 0.08, 0.12))
    first = load_or_plan(model, ROBOTIQ_2F140, FAST, root=tmp_path)
    assert first.planned and first.path.is_file() and first.path.parent == tmp_path / "grasps"
    assert len(first.grasps) > 0

    def fail(*_args: object, **_kw: object) -> None:
        raise AssertionError("planned although the cache holds the grasps")

    monkeypatch.setattr(cache_mod, "plan_antipodal_grasps", fail)
    second = load_or_plan(model, ROBOTIQ_2F140, FAST, root=tmp_path)
    assert not second.planned and second.path == first.path
    np.testing.assert_array_equal(second.grasps.T_frame_grasp, first.grasps.T_frame_grasp)
    np.testing.assert_array_equal(second.grasps.normals, first.grasps.normals)
    assert second.report is not None and second.report.n_grasps == len(first.grasps)


def test_changed_mesh_gripper_or_setting_plans_again(tmp_path: Path) -> None:
    model = _box_model((0.05, 0.08, 0.12))
    base = load_or_plan(model, ROBOTIQ_2F140, FAST, root=tmp_path)
    changed_mesh = _box_model((0.05, 0.08, 0.121))
    assert load_or_plan(changed_mesh, ROBOTIQ_2F140, FAST, root=tmp_path).planned
    assert load_or_plan(model, ROBOTIQ_2F85, FAST, root=tmp_path).planned
    other = dataclasses.replace(FAST, friction_cone_deg=20.0)
    again = load_or_plan(model, ROBOTIQ_2F140, other, root=tmp_path)
    assert again.planned and again.path != base.path
    # The original entry is still there and still used.
    assert not load_or_plan(model, ROBOTIQ_2F140, FAST, root=tmp_path).planned


def test_key_depends_on_content_not_on_the_id() -> None:
    a, b = _box_model((0.05, 0.08, 0.12), "a"), _box_model((0.05, 0.08, 0.12), "b")
    assert cache_key(a, ROBOTIQ_2F140, FAST) == cache_key(b, ROBOTIQ_2F140, FAST)
    assert cache_key(a, ROBOTIQ_2F140, FAST) != cache_key(a, ROBOTIQ_2F140, AntipodalConfig())


def test_environment_variable_sets_the_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "c"))
    assert cache_root() == tmp_path / "c"
    model = _box_model((0.04, 0.06, 0.1))
    got = load_or_plan(model, ROBOTIQ_2F140, FAST)
    assert got.path.parent == tmp_path / "c" / "grasps"


def test_broken_file_is_replanned(tmp_path: Path) -> None:
    model = _box_model((0.05, 0.08, 0.12))
    first = load_or_plan(model, ROBOTIQ_2F140, FAST, root=tmp_path)
    first.path.write_bytes(b"not an npz file")
    assert load_cached(model, ROBOTIQ_2F140, FAST, root=tmp_path) is None
    assert load_or_plan(model, ROBOTIQ_2F140, FAST, root=tmp_path).planned
