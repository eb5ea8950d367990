"""Shared test fixtures: headless rendering, the YCB folder, simple object models."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@pytest.fixture(scope="module")
def one_open3d_thread() -> Iterator[None]:
    """Open3D held to one thread for the module: its RANSAC and ICP reduce in thread order, so they
    repeat bit for bit only on one thread (as sweep workers run, ``beltgrasp.parallel``)."""
    import open3d as o3d

    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    yield
    o3d.utility.set_max_threads(before)


@pytest.fixture(scope="session")
def ycb_root() -> Path:
    """The real YCB scans beside the checkout (../shared/ycb); skips the test when absent."""
    from beltgrasp.objects.ycb import find_ycb_root

    root = find_ycb_root()
    if root is None:
        pytest.skip("../shared/ycb (the YCB scans) is not beside this checkout; set BELTGRASP_YCB_ROOT")
    return root
