"""Fixtures of the pipeline's tests."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture(scope="module")
def twin_world() -> Iterator[Any]:
    """The twin of P1-C1-A1 at 5.5 cm/s (the real cell, arm and camera), without video: a module's
    tests move its arm and read its kinematics; the scenario's objects lie on the belt upstream."""
    from beltgrasp.experiments.episode import episode_world
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects import open_database

    settings = Settings().with_overrides({"episode": {"record_video": False}})
    with episode_world("P1-C1-A1", 5.5, open_database("builtin"), settings) as scene:
        yield scene.world


@pytest.fixture(scope="module")
def frozen_twin_scene() -> Iterator[Any]:
    """The twin's scene of P1-C1-A1 at 5.5 cm/s (world, segmenter, database) with compute charged no
    world time, so what a module's tests run on it does not depend on the machine's load."""
    from beltgrasp.experiments.episode import episode_world
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects import open_database

    settings = Settings().with_overrides(
        {"clock": {"compute_time_scale": 0.0}, "episode": {"record_video": False}}
    )
    with episode_world("P1-C1-A1", 5.5, open_database("builtin"), settings) as scene:
        yield scene
