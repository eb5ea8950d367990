"""Thread pools of the numeric libraries, held for workers and episodes (``beltgrasp.parallel``)."""

from __future__ import annotations

import open3d as o3d

from beltgrasp.parallel import open3d_threads


def test_open3d_is_held_to_one_thread_and_given_back() -> None:
    before = o3d.utility.get_max_threads()
    with open3d_threads(1):
        assert o3d.utility.get_max_threads() == 1
    assert o3d.utility.get_max_threads() == before
