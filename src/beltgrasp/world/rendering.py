"""One-scene RGB + metric depth + segmentation capture with MuJoCo's offscreen renderer.

``mujoco.Renderer`` renders once per output (RGB, depth, ids: three scene updates and three passes).
Here the scene is updated once and rendered twice: a normal pass for colour and a segmentation pass
whose colour buffer holds the geom ids and whose depth buffer gives the metric depth (MuJoCo itself
reads depth from the segmentation pass, for precision at range). It uses the renderer's internals,
checked against the pinned MuJoCo 4.0.1; should they change, it falls back to the three-pass path.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray


def _depth_from_buffer(z: NDArray[np.float32], model: mujoco.MjModel) -> NDArray[np.float32]:
    """Metric depth from MuJoCo's reversed-Z depth buffer (perspective camera)."""
    extent = model.stat.extent
    znear = np.float32(model.vis.map.znear * extent)
    zfar = np.float32(model.vis.map.zfar * extent)
    c = -(zfar + znear) / (zfar - znear)
    d = -(np.float32(2) * zfar * znear) / (zfar - znear)
    c = np.float32(-0.5) * c - np.float32(0.5)
    d = np.float32(-0.5) * d
    return (d / (z.astype(np.float64) + c)).astype(np.float32)


def render_rgbd_ids(
    renderer: mujoco.Renderer,
    data: mujoco.MjData,
    camera: str,
    scene_option: mujoco.MjvOption,
    with_ids: bool = True,
    with_rgb: bool = True,
) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32] | None]:
    """RGB (h, w, 3), metric depth (h, w) and (geom id, object type) per pixel (h, w, 2) or None.

    With ``with_rgb`` False the colour pass is skipped and the RGB image is black (for consumers that
    use depth only, such as the depth-based clutter tracker), halving the cost.
    """
    scene = getattr(renderer, "_scene", None)
    ctx = getattr(renderer, "_mjr_context", None)
    rect = getattr(renderer, "_rect", None)
    if scene is None or ctx is None or rect is None:  # pragma: no cover - MuJoCo internals changed
        return _three_pass(renderer, data, camera, scene_option, with_ids)
    gl = getattr(renderer, "_gl_context", None)
    renderer.update_scene(data, camera=camera, scene_option=scene_option)
    if gl:
        gl.make_current()
    h, w = renderer.height, renderer.width
    rgb = np.zeros((h, w, 3), dtype=np.uint8)
    if with_rgb:
        mujoco.mjr_render(rect, scene, ctx)
        mujoco.mjr_readPixels(rgb, None, rect, ctx)
    flags = scene.flags.copy()
    try:
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        seg_rgb = np.empty((h, w, 3), dtype=np.uint8)
        zbuf = np.empty((h, w), dtype=np.float32)
        mujoco.mjr_render(rect, scene, ctx)
        mujoco.mjr_readPixels(seg_rgb, zbuf, rect, ctx)
    finally:
        np.copyto(scene.flags, flags)
    depth = _depth_from_buffer(zbuf, renderer.model)
    ids = None
    if with_ids:
        s = seg_rgb.astype(np.uint32)
        segimage = s[..., 0] + s[..., 1] * (2**8) + s[..., 2] * (2**16)
        n = scene.ngeom
        table = np.full((n + 1, 2), -1, dtype=np.int32)
        geoms = [g for g in scene.geoms[:n] if g.segid != -1]
        if geoms:
            segids = np.array([g.segid + 1 for g in geoms], dtype=np.int64)
            table[segids, 0] = [g.objid for g in geoms]
            table[segids, 1] = [g.objtype for g in geoms]
        ids = np.flipud(table[np.minimum(segimage, n)])
    # EGL and OSMesa framebuffers are bottom-up.
    return np.flipud(rgb), np.flipud(depth), ids


def _three_pass(
    renderer: mujoco.Renderer,
    data: mujoco.MjData,
    camera: str,
    scene_option: mujoco.MjvOption,
    with_ids: bool,
) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32] | None]:
    renderer.update_scene(data, camera=camera, scene_option=scene_option)
    rgb = renderer.render().copy()
    renderer.enable_depth_rendering()
    renderer.update_scene(data, camera=camera, scene_option=scene_option)
    depth = renderer.render().copy()
    renderer.disable_depth_rendering()
    ids = None
    if with_ids:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera=camera, scene_option=scene_option)
        ids = renderer.render().copy()
        renderer.disable_segmentation_rendering()
    return rgb, depth, ids
