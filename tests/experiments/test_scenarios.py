"""The paper's 150 scenarios and user scenario files: ids, determinism, density, no interpenetration."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from beltgrasp.cell import BeltConfig
from beltgrasp.config import from_dict
from beltgrasp.errors import InputDataError
from beltgrasp.experiments.scenarios import load_scenario
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.scenarios import neighbour_gaps_m, parse_scenario_id, scenario_ids
from beltgrasp.world.config import WorkcellConfig

BELT = BeltConfig()


def _check_dense_and_on_belt(
    scenario_id: str, workcell: WorkcellConfig | None = None, database: ObjectDatabase | None = None
) -> None:
    s = load_scenario(scenario_id, workcell, database=database)
    belt = BELT if workcell is None else workcell.belt
    pattern = parse_scenario_id(scenario_id)[0]
    names = [o.model.model_id for o in s.objects]
    if pattern == "P1":
        assert len(names) == 3 and len(set(names)) == 1
    elif pattern == "P2":
        assert len(names) == 3 and len(set(names)) == 3
    else:
        assert len(names) == 5 and len(set(names)) == 5
    # Every object touches or nearly touches another (gap ≤ 1 cm), none overlaps another by > 1 mm.
    gaps = neighbour_gaps_m(s)
    assert np.all(gaps <= 0.010), f"{scenario_id}: nearest gaps {gaps}"
    assert s.max_penetration_m <= 0.001, f"{scenario_id}: penetration {s.max_penetration_m}"
    for o in s.objects:
        v = o.model.mesh.vertices @ o.T_world_object[:3, :3].T + o.T_world_object[:3, 3]
        assert np.all(np.abs(v[:, 1] - belt.center_y_m) <= belt.width_m / 2), f"{scenario_id}: off the belt"
        assert v[:, 2].min() > belt.top_z_m - 0.002, f"{scenario_id}: below the belt surface"
        assert abs(v[:, 0].mean() - belt.clutter_start_x_m) < 0.25, f"{scenario_id}: not at the belt's start"
        assert o.T_world_object[2, 2] > 0.95, f"{scenario_id}: {o.name} tipped over while settling"


def test_there_are_150_ids() -> None:
    ids = scenario_ids()
    assert len(ids) == 150 and len(set(ids)) == 150
    assert ids[0] == "P1-C1-A1" and ids[-1] == "P3-C5-A10"


def test_unknown_id_is_a_clear_error() -> None:
    with pytest.raises(InputDataError, match="P4-C1-A1"):
        parse_scenario_id("P4-C1-A1")
    with pytest.raises(InputDataError, match="scenarios list"):
        load_scenario("P1-C6-A1")


def test_same_id_same_scene_bit_for_bit() -> None:
    a = json.dumps(load_scenario("P2-C3-A5").to_json())
    b = json.dumps(load_scenario("P2-C3-A5", settle=True).to_json())
    assert a == b
    assert (
        load_scenario("P2-C3-A5", settle=False).to_json() != load_scenario("P2-C3-A6", settle=False).to_json()
    )


# All 150 run in about a minute with a cold cache (arranging, settling, exact mesh distances).
@pytest.mark.parametrize("scenario_id", scenario_ids())
def test_every_scenario_is_dense_and_settled(scenario_id: str) -> None:
    _check_dense_and_on_belt(scenario_id)


def test_scenarios_are_arranged_on_the_configured_belt() -> None:
    # A belt 5 cm higher, wider, off-centre, with the clutter starting further upstream: the clutter
    # sits on that belt (it used to be arranged on the default belt whatever the user's).
    belt = {"top_z_m": 0.05, "width_m": 0.45, "center_y_m": 0.55, "clutter_start_x_m": -1.30}
    workcell = from_dict(WorkcellConfig, {"cell": {"belt": belt}})
    _check_dense_and_on_belt("P3-C2-A4", workcell)
    default = load_scenario("P3-C2-A4")
    moved = load_scenario("P3-C2-A4", workcell)
    dz = [
        b.T_world_object[2, 3] - a.T_world_object[2, 3]
        for a, b in zip(default.objects, moved.objects, strict=True)
    ]
    assert np.allclose(dz, 0.05, atol=0.003)


def test_scenario_file_with_ycb_meshes_and_auto_poses(tmp_path: Path, ycb_root: Path) -> None:
    items = ["005_tomato_soup_can", "004_sugar_box", "006_mustard_bottle"]
    cats = ["can", "box", "bottle"]
    lines = ['name = "three_ycb"']
    for item, cat in zip(items, cats, strict=True):
        mesh = ycb_root / item / "google_16k" / "textured.obj"
        lines += ["[[objects]]", f'mesh = "{mesh}"', f'category = "{cat}"', 'pose = "auto"']
    path = tmp_path / "three.toml"
    path.write_text("\n".join(lines) + "\n")
    s = load_scenario(str(path))
    assert [o.model.category for o in s.objects] == cats
    assert set(s.excluded_model_ids) == set(items)
    assert np.all(neighbour_gaps_m(s) <= 0.010)
    assert s.max_penetration_m <= 0.001


def test_scenario_file_errors_name_the_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[objects]]\nmesh = "/nonexistent/thing.obj"\ncategory = "can"\n')
    with pytest.raises(InputDataError, match=r"thing\.obj"):
        load_scenario(str(bad))
    empty = tmp_path / "empty.json"
    empty.write_text('{"objects": []}')
    with pytest.raises(InputDataError, match="no objects"):
        load_scenario(str(empty))
    typo = tmp_path / "typo.toml"
    typo.write_text('[[objects]]\nmesh = "x.obj"\ncategroy = "can"\n')
    with pytest.raises(InputDataError, match=r"mesh' and 'category"):
        load_scenario(str(typo))


@pytest.mark.slow
@pytest.mark.ycb
@pytest.mark.parametrize("scenario_id", ["real-P1-C4-A3", "real-P2-C2-A5", "real-P3-C5-A10"])
def test_real_scan_scenarios_are_dense_and_settled(scenario_id: str, ycb_root: Path) -> None:
    from beltgrasp.objects.ycb import YcbDatabase

    _check_dense_and_on_belt(scenario_id, database=YcbDatabase(ycb_root))


@pytest.mark.ycb
def test_a_real_scan_draw_that_leaves_no_room_is_drawn_again(ycb_root: Path) -> None:
    # real-P3-C4-A2's first draw packs four scaled scans so wide that the fifth (a die) cannot be
    # placed within the belt: the sweep's episode crashed on it. The next draw fits all five.
    from beltgrasp.objects.ycb import YcbDatabase

    _check_dense_and_on_belt("real-P3-C4-A2", database=YcbDatabase(ycb_root))
