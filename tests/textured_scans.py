"""A concave, textured scan written as a scanner leaves it, for the user-mesh and real-scan tests."""

from __future__ import annotations

from pathlib import Path

TEXTURE_LEFT_RGB = (200, 40, 30)
"""Colour of the test scan's texture where the scan's x < 0 (red)."""
TEXTURE_RIGHT_RGB = (30, 70, 210)
"""Colour of the test scan's texture where the scan's x > 0 (blue)."""


def write_textured_cup(folder: Path, stem: str = "textured", with_hulls: bool = True) -> Path:
    """Write a concave, textured scan as a scanner would: ``<stem>.obj`` + MTL + PNG texture.

    The cup (open top, 4 mm wall) has texture coordinates that map its x < 0 half to the left half of
    the texture (:data:`TEXTURE_LEFT_RGB`) and its x > 0 half to the right half (:data:`TEXTURE_RIGHT_RGB`),
    so a rendered frame shows whether the texture was drawn. With ``with_hulls`` its convex pieces go
    beside it as ``<stem>_vhacd.stl`` (the YCB naming). Returns the OBJ's path.
    """
    import numpy as np
    import trimesh
    from PIL import Image

    from beltgrasp.objects.meshes import union_mesh
    from beltgrasp.objects.shapes import cup_parts

    folder.mkdir(parents=True, exist_ok=True)
    parts = cup_parts(0.036, 0.042, 0.09, wall_m=0.004, bottom_m=0.006)
    mesh = union_mesh(parts)
    # The scan's own frame is not canonical: shifted, as a scanner leaves it.
    shift = np.array([0.013, -0.021, 0.004])
    mesh.apply_translation(shift)
    for p in parts:
        p.apply_translation(shift)
    # Cut at x = 0 so that no triangle spans both colours; each half gets its own texture coordinates.
    halves = [mesh.slice_plane(shift, normal) for normal in ([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0])]
    vertices = np.vstack([h.vertices for h in halves])
    faces = np.vstack([halves[0].faces, halves[1].faces + len(halves[0].vertices)])
    u = np.concatenate([np.full(len(halves[0].vertices), 0.25), np.full(len(halves[1].vertices), 0.75)])
    uv = np.column_stack([u, np.full(len(u), 0.5)])
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    texture = np.zeros((64, 64, 3), dtype=np.uint8)
    texture[:, :32] = TEXTURE_LEFT_RGB
    texture[:, 32:] = TEXTURE_RIGHT_RGB
    material = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(texture))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    obj = folder / f"{stem}.obj"
    mesh.export(obj)
    if with_hulls:
        trimesh.util.concatenate(parts).export(folder / f"{stem}_vhacd.stl")
    return obj
