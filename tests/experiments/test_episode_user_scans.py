"""User scans in episodes: a YCB-layout scan the database does not hold runs, textured, as convex pieces.

The scan is written here (a textured cup, concave, with its V-HACD pieces), in the YCB layout
``<name>/google_16k/textured.obj`` under a name no database holds, so these paths are checked on an
object they have never seen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from beltgrasp.experiments.episode import episode_world, run_episode
from beltgrasp.experiments.settings import Settings
from beltgrasp.objects import open_database
from beltgrasp.objects.ycb import YcbDatabase
from textured_scans import write_textured_cup
from ycb_folders import write_ycb_folder

pytestmark = pytest.mark.usefixtures("one_open3d_thread")

FROZEN = Settings().with_overrides({"clock": {"compute_time_scale": 0.0}})
SPEED = 5.5


def _scenario_file(tmp_path: Path, item: str) -> Path:
    mesh = write_textured_cup(tmp_path / "scans" / item / "google_16k", stem="textured")
    path = tmp_path / "my_cup.toml"
    path.write_text(f'name = "my_cup"\n[[objects]]\nmesh = "{mesh}"\ncategory = "cup"\npose = "auto"\n')
    return path


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_a_ycb_layout_scan_the_database_lacks_is_placed_and_nothing_is_excluded(
    tmp_path: Path, cache: Path
) -> None:
    scenario = _scenario_file(tmp_path, "901_my_cup")
    database = YcbDatabase(write_ycb_folder(tmp_path / "db", ("002_master_chef_can", "025_mug")))
    with episode_world(str(scenario), SPEED, database, FROZEN) as scene:
        assert scene.scenario.excluded_model_ids == ("901_my_cup",)
        assert scene.excluded_model_ids == ()  # the database does not hold it: nothing to leave out
        assert scene.database.ids() == database.ids()
        (placed,) = scene.world.placed_objects
        assert placed.model.category == "cup" and placed.model.texture_path is not None
        assert len(placed.model.collision_hulls) > 1  # its V-HACD pieces, not one convex hull
    # A database that holds the scan's name leaves it out, and only it.
    root = write_ycb_folder(tmp_path / "db2", ("025_mug",))
    write_textured_cup(root / "901_my_cup" / "google_16k", stem="textured")
    holding = YcbDatabase(root)
    with episode_world(str(scenario), SPEED, holding, FROZEN) as scene:
        assert scene.excluded_model_ids == ("901_my_cup",)
        assert scene.database.ids() == ("025_mug",)


def _check_ran(ep: dict[str, Any]) -> None:
    assert ep["error"] is None, ep["error"]
    assert ep["targets"] == 2 and ep["objects"][0]["category"] == "cup"
    (match,) = ep["matches"]
    assert match["reference"] is not None
    assert ep["attempts"] and ep["attempts"][0]["object"] is not None  # the cup was attempted


@pytest.mark.slow
def test_a_scenario_file_of_a_ycb_layout_scan_not_in_the_database_runs_an_episode(
    tmp_path: Path, cache: Path
) -> None:
    scenario = _scenario_file(tmp_path, "901_my_cup")
    ep = run_episode(str(scenario), SPEED, open_database("builtin"), tmp_path / "out", None, 0, FROZEN)
    _check_ran(ep)
    assert ep["excluded_model_ids"] == []


@pytest.mark.slow
@pytest.mark.ycb
def test_the_same_against_the_ycb_database(tmp_path: Path, ycb_root: Path) -> None:
    """The issue's case: ``--database ../shared/ycb`` and a scan whose name the folder lacks."""
    scenario = _scenario_file(tmp_path, "901_my_cup")
    database = open_database(str(ycb_root))
    assert "901_my_cup" not in database
    ep = run_episode(str(scenario), SPEED, database, None, None, 0, FROZEN)
    _check_ran(ep)
