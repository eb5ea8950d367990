"""Shared test fixtures: headless rendering, the YCB folder, simple object models."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@pytest.fixture(scope="session")
def ycb_root() -> Path:
    """The real YCB scans beside the checkout (../shared/ycb); skips the test when absent."""
    from beltgrasp.objects.ycb import find_ycb_root

    root = find_ycb_root()
    if root is None:
        pytest.skip("../shared/ycb (the YCB scans) is not beside this checkout; set BELTGRASP_YCB_ROOT")
    return root
