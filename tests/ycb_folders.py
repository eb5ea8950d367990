"""A YCB-layout database folder made of built-in models, for tests that need a YCB folder but not
the real scans (shared by the sweep, episode and prepare tests)."""

from __future__ import annotations

from pathlib import Path

import trimesh

from beltgrasp.objects.builtin import build_builtin


def write_ycb_folder(root: Path, model_ids: tuple[str, ...]) -> Path:
    """A folder in the YCB layout (``<id>/google_16k/textured.obj`` and ``textured_vhacd.stl``)
    holding these built-in models' meshes and collision hulls, as the scans have them."""
    for model_id in model_ids:
        model = build_builtin(model_id)
        folder = root / model_id / "google_16k"
        folder.mkdir(parents=True)
        model.mesh.export(folder / "textured.obj")
        trimesh.util.concatenate(list(model.collision_hulls)).export(folder / "textured_vhacd.stl")
    return root
