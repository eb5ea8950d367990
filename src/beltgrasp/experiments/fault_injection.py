"""Faults injected into an episode in the twin, where the real cell would suffer them.

:func:`inject` wraps the world the pipeline is handed (:class:`FaultyWorld`: its camera becomes a
:class:`FaultyCamera`), the segmenter (:class:`FaultySegmenter`), and hooks the belt, the objects
and the process into the simulator's steps. The pipeline is not told: it has to cope, as on the cell.
What each fault is and the response it must meet are in :mod:`beltgrasp.experiments.faults`. Every
injection is logged (:class:`FaultLog`) into the episode's record, so a soak can count faults and
tell which outcome followed which.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
import os
import re
import signal
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ServiceUnavailableError
from beltgrasp.experiments.faults import FaultsConfig
from beltgrasp.interfaces import Camera, RGBDFrame
from beltgrasp.perception.segmentation import Detection, Segmenter
from beltgrasp.world.sim import SimWorld
from beltgrasp.world.sim_frame import instance_ids_of

log = logging.getLogger(__name__)

CAPTURE_PERIOD_S = 1.0 / 30.0
"""How long a single capture waits for the next frame when one is dropped (the D435 at 30 Hz)."""

MAX_DROPPED_CAPTURES = 30
"""Frames a capture waits for (one second at 30 Hz) before it gives up: the camera is down."""

SCRAMBLE_DEPTH_M = 0.12
"""Half-range of the depth noise on an object whose registration is made to fail, metres (what a
specular or transparent surface gives a structured-light sensor: depth all over the place)."""


@dataclass
class FaultLog:
    """The faults injected into one episode, in order.

    Attributes:
        events: one dict per injection: ``fault`` (its name in :data:`~.faults.FAULTS`), ``at_s``
            (world time) and what was done.
    """

    events: list[dict[str, Any]] = field(default_factory=list)

    def add(self, fault: str, at_s: float, **details: Any) -> None:
        """Record one injection."""
        self.events.append({"fault": fault, "at_s": round(float(at_s), 4), **details})
        log.info("fault injected: %s at %.3f s %s", fault, at_s, details or "")

    def counts(self) -> dict[str, int]:
        """Injections per fault."""
        out: dict[str, int] = {}
        for e in self.events:
            out[e["fault"]] = out.get(e["fault"], 0) + 1
        return out


class FaultyCamera:
    """A camera whose frames are dropped, late, holed or scrambled (per :class:`FaultsConfig`).

    Args:
        inner: the real camera.
        world: the world (its clock lets time pass while a frame is late or awaited).
        config: the faults.
        rng: the draws.
        faults: where injections are logged.
    """

    def __init__(
        self, inner: Camera, world: SimWorld, config: FaultsConfig, rng: np.random.Generator, faults: FaultLog
    ) -> None:
        self._inner = inner
        self._world = world
        self._cfg = config
        self._rng = rng
        self._log = faults
        self._scrambled: set[int] | None = None  # objects whose depth is scrambled (drawn once)

    @property
    def intrinsics(self) -> Any:
        return self._inner.intrinsics

    @property
    def T_flange_camera(self) -> NDArray[np.float64]:
        return self._inner.T_flange_camera

    def __getattr__(self, name: str) -> Any:  # the twin's extras (T_world_camera, ...) pass through
        return getattr(self._inner, name)

    def capture(self, **kwargs: Any) -> RGBDFrame:
        """One frame; a dropped one is replaced by the next, a period later.

        Raises:
            ServiceUnavailableError: :data:`MAX_DROPPED_CAPTURES` frames in a row were dropped.
        """
        clock = self._world.clock
        dropped = 0
        while self._cfg.frame_drop_p > 0.0 and self._rng.random() < self._cfg.frame_drop_p:
            self._log.add("frame_drop", clock.now_s(), source="capture")
            clock.wait(CAPTURE_PERIOD_S, "fault:frame_drop")
            dropped += 1
            if dropped >= MAX_DROPPED_CAPTURES:
                raise ServiceUnavailableError(
                    f"the camera delivered no frame in {dropped} frame periods "
                    f"({dropped * CAPTURE_PERIOD_S:.1f} s): check its cable and stream"
                )
        return self._deliver(self._inner.capture(**kwargs))

    def stream(self, duration_s: float, fps: float, **kwargs: Any) -> Iterator[RGBDFrame]:
        """The inner stream with frames dropped (never yielded) and late (yielded after their lag)."""
        for frame in self._inner.stream(duration_s, fps, **kwargs):
            if self._cfg.frame_drop_p > 0.0 and self._rng.random() < self._cfg.frame_drop_p:
                self._log.add("frame_drop", frame.stamp_s, source="stream")
                continue
            yield self._deliver(frame)

    def _deliver(self, frame: RGBDFrame) -> RGBDFrame:
        frame = self._corrupted(frame)
        c = self._cfg
        if c.frame_late_p > 0.0 and self._rng.random() < c.frame_late_p:
            lag = float(self._rng.uniform(0.0, c.frame_late_max_s)) or c.frame_late_max_s
            self._log.add("frame_late", frame.stamp_s, lag_s=round(lag, 4))
            self._world.clock.wait(lag, "fault:frame_late")  # exposed at stamp_s, here only now
        return frame

    def _corrupted(self, frame: RGBDFrame) -> RGBDFrame:
        c = self._cfg
        depth = frame.depth_m
        ids = instance_ids_of(frame)
        if c.registration_fail_p > 0.0 and ids is not None:
            depth = self._scramble(frame, ids, depth)
        if c.depth_patch_p > 0.0 and self._rng.random() < c.depth_patch_p:
            depth = depth.copy()
            h, w = depth.shape
            s = min(c.depth_patch_px, h, w)
            corners = []
            for _ in range(c.depth_patches):
                v, u = int(self._rng.integers(0, h - s + 1)), int(self._rng.integers(0, w - s + 1))
                depth[v : v + s, u : u + s] = 0.0
                corners.append([u, v])
            self._log.add("depth_patches", frame.stamp_s, patches_uv=corners, side_px=s)
        return frame if depth is frame.depth_m else dataclasses.replace(frame, depth_m=depth)

    def _scramble(
        self, frame: RGBDFrame, ids: NDArray[np.int32], depth: NDArray[np.float32]
    ) -> NDArray[np.float32]:
        present = [int(i) for i in np.unique(ids[ids >= 0])]
        if self._scrambled is None and present:  # drawn at the first frame with objects: the global view
            self._scrambled = {i for i in present if self._rng.random() < self._cfg.registration_fail_p}
            for i in sorted(self._scrambled):
                self._log.add("registration", frame.stamp_s, instance=i)
        if not self._scrambled:  # None (no object seen yet) or empty (none drawn)
            return depth
        out = depth.copy()
        mask = np.isin(ids, sorted(self._scrambled)) & (out > 0.0)
        noise = self._rng.uniform(-SCRAMBLE_DEPTH_M, SCRAMBLE_DEPTH_M, int(mask.sum()))
        out[mask] = np.maximum(out[mask] + noise.astype(np.float32), np.float32(0.05))
        return out


class FaultySegmenter:
    """A segmenter that misses objects or splits their masks in two (per :class:`FaultsConfig`)."""

    def __init__(
        self, inner: Segmenter, config: FaultsConfig, rng: np.random.Generator, faults: FaultLog
    ) -> None:
        self._inner = inner
        self._cfg = config
        self._rng = rng
        self._log = faults

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        """The inner detections, some missed, some split across their long axis."""
        out: list[Detection] = []
        for det in self._inner.segment(frame):
            if self._rng.random() < self._cfg.segment_miss_p:
                self._log.add("segment_miss", frame.stamp_s, instance=det.instance_index)
                continue
            if self._rng.random() < self._cfg.segment_split_p:
                halves = split_mask(det.mask)
                if halves is not None:
                    self._log.add("segment_split", frame.stamp_s, instance=det.instance_index)
                    out.extend(
                        Detection.from_mask(m, det.category, det.confidence, det.instance_index)
                        for m in halves
                    )
                    continue
            out.append(det)
        return out


def split_mask(mask: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]] | None:
    """A mask cut in two across its long axis, at its median (None if it has under 2 pixels)."""
    v, u = np.nonzero(mask)
    if len(u) < 2:
        return None
    pts = np.column_stack([u, v]).astype(float)
    centred = pts - pts.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    along = centred @ axis
    first = along <= np.median(along)
    if first.all() or not first.any():
        return None
    a = np.zeros_like(mask, dtype=bool)
    b = np.zeros_like(mask, dtype=bool)
    a[v[first], u[first]] = True
    b[v[~first], u[~first]] = True
    return a, b


class FaultyWorld:
    """The world the pipeline is handed: the twin, its camera faulty; all else passes through."""

    def __init__(self, world: SimWorld, camera: FaultyCamera) -> None:
        self._world = world
        self._camera = camera

    @property
    def camera(self) -> FaultyCamera:
        return self._camera

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)


class _AfterT2:
    """Fires once, a drawn delay after ``t_2``: when the arm first moves after the local view's stream
    began (other than to a local view moved downstream), the speed has been estimated."""

    def __init__(self, world: SimWorld, delay_s: float) -> None:
        self._world = world
        self._delay_s = delay_s
        self._seen = 0
        self._streamed = False
        self.at_s: float | None = None

    def due(self) -> bool:
        if self.at_s is None:
            new = self._world.clock.timeline_since(self._seen)
            self._seen += len(new)
            for entry in new:
                if entry.stage == "sense:stream":
                    self._streamed = True
                elif self._streamed and entry.kind == "motion" and entry.stage != "motion:to_local_view":
                    self.at_s = entry.start_s + self._delay_s
                    break
        return self.at_s is not None and self._world.data.time >= self.at_s


def _world_hooks(
    world: SimWorld, config: FaultsConfig, rng: np.random.Generator, faults: FaultLog, episode: str
) -> None:
    """Hook the belt-speed step, the slide and the worker kill into the simulator's steps.

    The kill's marker is per episode (``episode`` names it), so each episode of a sweep with the
    fault is killed once, and its re-run is not."""
    step = _AfterT2(world, float(rng.uniform(0.0, config.speed_step_within_s)))
    step_on = rng.random() < config.speed_step_p
    drawn_sign = 1.0 if rng.random() < 0.5 else -1.0
    step_sign = float(config.speed_step_sign) if config.speed_step_sign else drawn_sign
    slide = _AfterT2(world, float(rng.uniform(0.0, config.slide_within_s)))
    slide_on = rng.random() < config.slide_p
    slide_angle = float(rng.uniform(-np.pi, np.pi))
    slide_pick = float(rng.random())
    state = {"step": not step_on, "slide": not slide_on, "kill": config.worker_kill_at_s < 0.0}

    def hook() -> None:
        now = float(world.data.time)
        if not state["step"] and step.due():
            state["step"] = True
            v = world.belt.speed_m_s()
            v_new = v * (1.0 + step_sign * config.speed_step_fraction)
            world.belt.set_speed(v_new)
            faults.add("speed_step", now, from_m_s=round(v, 5), to_m_s=round(v_new, 5))
        if not state["slide"] and slide.due():
            state["slide"] = True
            loose = _on_the_belt(world)
            if loose:
                i = loose[min(int(slide_pick * len(loose)), len(loose) - 1)]
                d = config.slide_m * np.array([np.cos(slide_angle), np.sin(slide_angle), 0.0])
                world.shift_object(i, d)
                faults.add("slide", now, instance=i, delta_xyz_m=[round(float(x), 4) for x in d])
        if not state["kill"] and now >= config.worker_kill_at_s:
            state["kill"] = True
            _kill_worker(_marker(config.worker_kill_marker, episode), now, faults)

    world.add_step_hook(hook)


def _on_the_belt(world: SimWorld) -> list[int]:
    """The objects lying on the belt now (not held, not in the box, not fallen off)."""
    belt = world.cell.belt
    held = set(world.held_instances())
    out = []
    for i in range(len(world.placed_objects)):
        p = world.object_pose(i)[:3, 3]
        on = (
            belt.upstream_x_m <= p[0] <= belt.downstream_x_m
            and abs(p[1] - belt.center_y_m) <= belt.width_m / 2.0
            and belt.top_z_m - 0.01 <= p[2] <= belt.top_z_m + 0.25
        )
        if on and i not in held:
            out.append(i)
    return out


def _kill_worker(marker: Path, now_s: float, faults: FaultLog) -> None:
    """SIGKILL this process, once per marker; a re-run finds the marker and notes the earlier kill."""
    if marker.exists():
        faults.add("worker_kill", now_s, killed=False, note="re-run after the worker was killed here")
        return
    if multiprocessing.parent_process() is None:
        # Never kill a user's own session: the fault is for sweep workers, whose pool re-runs it.
        log.warning("worker_kill fault ignored: this is not a sweep worker process")
        faults.add("worker_kill", now_s, killed=False, note="not a worker process")
        return
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(f"killed at world time {now_s:.3f} s, pid {os.getpid()}\n")
    os.kill(os.getpid(), signal.SIGKILL)


def _marker(base: str, episode: str) -> Path:
    """The kill marker of one episode: ``base`` with the episode's name appended (path-safe)."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", episode)
    return Path(f"{base}.{safe}") if safe else Path(base)


def inject(
    world: SimWorld, segmenter: Segmenter, config: FaultsConfig, episode_seed: int, episode: str = ""
) -> tuple[FaultyWorld | SimWorld, Segmenter, FaultLog]:
    """The world and segmenter to hand the pipeline, with ``config``'s faults in them, and their log.

    ``episode`` names the episode (its kill marker). With no fault active both come back unchanged
    (and the log stays empty).
    """
    faults = FaultLog()
    if not config.active:
        return world, segmenter, faults
    rngs = [np.random.default_rng([config.seed, episode_seed, k]) for k in range(3)]
    seg: Segmenter = (
        FaultySegmenter(segmenter, config, rngs[1], faults) if config.segmenter_faults else segmenter
    )
    if config.world_faults:
        _world_hooks(world, config, rngs[2], faults, episode)
    if not config.camera_faults:
        return world, seg, faults
    return FaultyWorld(world, FaultyCamera(world.camera, world, config, rngs[0], faults)), seg, faults
