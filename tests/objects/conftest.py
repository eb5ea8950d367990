"""Fixtures for the object tests: the YCB index."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="session")
def ycb_index(ycb_root: Path) -> dict[str, np.ndarray]:
    """Extents (3,) [m] of every scan in ../shared/ycb/INDEX.tsv, in the scan frame."""
    with open(ycb_root / "INDEX.tsv", newline="") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    return {
        r["object"]: np.array([float(r["extent_x_m"]), float(r["extent_y_m"]), float(r["extent_z_m"])])
        for r in rows
    }
