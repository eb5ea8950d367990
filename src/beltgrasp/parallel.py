"""Worker processes that do not fight over the two cores: one numeric thread each.

Spawned workers read these variables when they import numpy (and BLAS, OpenMP), which happens before
any initializer runs, so the parent sets them in its own environment while it spawns the workers.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping

NUMERIC_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
"""Thread-pool sizes of the numeric libraries (OpenMP, OpenBLAS, MKL, numexpr)."""


def one_thread_env() -> dict[str, str]:
    """Each numeric library limited to one thread."""
    return dict.fromkeys(NUMERIC_THREAD_VARS, "1")


@contextlib.contextmanager
def environment(env: Mapping[str, str]) -> Iterator[None]:
    """Set ``env`` in ``os.environ`` for the duration (processes spawned meanwhile inherit it)."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def open3d_threads(n: int) -> Iterator[None]:
    """Open3D's own thread pool held to ``n`` threads for the duration.

    Open3D sizes its pool from the machine's cores, not from ``OMP_NUM_THREADS`` (measured here: 2
    threads with ``OMP_NUM_THREADS=1``), and its RANSAC and ICP sum in thread order, so on more than
    one thread a registration of the same cloud differs from run to run.
    """
    import open3d as o3d

    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(n)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)
