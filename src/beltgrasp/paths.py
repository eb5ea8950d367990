"""Where beltgrasp keeps derived data (planned grasps, features, converted textures, LLM answers)."""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "BELTGRASP_CACHE_DIR"


def cache_dir(*parts: str) -> Path:
    """A cache sub-directory, created on demand: ``$BELTGRASP_CACHE_DIR`` or ``~/.cache/beltgrasp``."""
    root = Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "beltgrasp")
    path = root.joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path
