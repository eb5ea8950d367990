"""The ``[faults]`` table: what goes wrong in an episode, each fault with a probability or a time, seeded.

A conveyor cell runs for hours; its sensors drop frames, its belt drifts, its services go down. Each
fault here is injected into the twin (:mod:`beltgrasp.experiments.fault_injection`) where the real
cell would suffer it (the camera, the segmenter's input, the belt, the objects, the worker process),
never into a stage's code, and each has one defined response, tested in ``tests/experiments``:

=================== ========================================================= ==============================
fault               injected as                                                the response
=================== ========================================================= ==============================
``frame_drop``      a frame never arrives (capture waits one period for the    streams go on with fewer
                    next; a stream skips it)                                   frames; stamps stay true
``frame_late``      a frame arrives up to ``frame_late_max_s`` after its       consumers time by the frame's
                    exposure (the world moves on meanwhile)                    ``stamp_s``, not by arrival
``depth_patches``   patches of missing depth (a glare, a cable in view)        holes are no points: clouds,
                                                                               tracker and registration skip
``segment_miss``    the segmenter misses an object at the global view          not planned; the rest are
``segment_split``   the segmenter splits an object's mask in two               each half matched on its own
``registration``    an object's depth is scrambled (specular, transparent), so its cloud is refused at once
                    its registration would fail                                (not a surface); others go on
``llm``             the LLM endpoint is down, past its timeout, or answers     the offline pre-screen takes
                    garbage (the soak serves it, :mod:`.llm_standin`)          over, with a warning
``speed_step``      the belt speed steps by ±``speed_step_fraction`` at a      the loop sees the departure,
                    random time within ``speed_step_within_s`` after ``t_2``   re-estimates v, re-plans
``slide``           one object slides ``slide_m`` on the belt (random          the target's track takes the
                    direction) within ``slide_within_s`` after ``t_2``         measured place at the pregrasp
``worker_kill``     the worker process is killed (SIGKILL) at world time       the sweep re-runs the episode
                    ``worker_kill_at_s``, once per episode                     in a fresh pool; one record
``journal_cut``     (soak level) the journal's last line is cut short, as by   dropped with a warning on
                    a power cut, and the soak resumes                          resume, and run again
=================== ========================================================= ==============================

Probabilities are per frame (camera faults), per detection (segmentation), per object
(registration) or per episode (the rest). Draws come from one generator seeded by ``seed`` and the
episode's seed, so an episode with faults replays exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

FAULTS: tuple[str, ...] = (
    "frame_drop",
    "frame_late",
    "depth_patches",
    "segment_miss",
    "segment_split",
    "registration",
    "llm",
    "speed_step",
    "slide",
    "worker_kill",
    "journal_cut",
)
"""Every fault a soak can draw (``--faults all``)."""

LLM_MODES = ("down", "slow", "garbage")
"""How the LLM endpoint misbehaves: refuses connections, answers after the timeout, answers nonsense."""


def _probability(name: str, p: float) -> None:
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"faults.{name} is a probability in [0, 1], got {p}")


@dataclass(frozen=True)
class FaultsConfig:
    """Faults injected into an episode in the twin (all off by default).

    Attributes:
        seed: seeds the fault draws, with the episode's seed.
        frame_drop_p: probability that a camera frame is dropped.
        frame_late_p: probability that a frame arrives late.
        frame_late_max_s: the most a late frame lags its exposure, seconds (uniform in (0, max]).
        depth_patch_p: probability that a frame has patches of missing depth.
        depth_patches: patches in such a frame.
        depth_patch_px: side of a square patch, pixels.
        segment_miss_p: probability that the segmenter misses an object at the global view.
        segment_split_p: probability that it splits an object's mask in two (across its long axis).
        registration_fail_p: probability that an object's depth is scrambled at the global view, so
            its registration fails.
        llm: how the LLM endpoint misbehaves ("" for not at all); the soak serves the endpoint and
            points the pre-screen at it.
        speed_step_p: probability that the belt speed steps in this episode.
        speed_step_fraction: the step, as a fraction of the speed.
        speed_step_sign: +1 faster, -1 slower, 0 drawn (either, evenly).
        speed_step_within_s: the step comes at a uniform time within this after ``t_2``, seconds.
        slide_p: probability that one object slides in this episode.
        slide_m: how far it slides on the belt, metres (in a uniformly drawn direction).
        slide_within_s: the slide comes at a uniform time within this after ``t_2``, seconds.
        worker_kill_at_s: world time at which the worker process kills itself, once (< 0: never).
        worker_kill_marker: file that records the kill, so the re-run is not killed again.
    """

    seed: int = 0
    frame_drop_p: float = 0.0
    frame_late_p: float = 0.0
    frame_late_max_s: float = 0.1
    depth_patch_p: float = 0.0
    depth_patches: int = 3
    depth_patch_px: int = 40
    segment_miss_p: float = 0.0
    segment_split_p: float = 0.0
    registration_fail_p: float = 0.0
    llm: Literal["", "down", "slow", "garbage"] = ""
    speed_step_p: float = 0.0
    speed_step_fraction: float = 0.3
    speed_step_sign: int = 0
    speed_step_within_s: float = 4.0
    slide_p: float = 0.0
    slide_m: float = 0.02
    slide_within_s: float = 4.0
    worker_kill_at_s: float = -1.0
    worker_kill_marker: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name.endswith("_p"):
                _probability(f.name, float(getattr(self, f.name)))
        if self.frame_late_max_s < 0.0 or self.speed_step_within_s < 0.0 or self.slide_within_s < 0.0:
            raise ValueError("faults: times (frame_late_max_s, *_within_s) must be >= 0")
        if self.depth_patches < 0 or self.depth_patch_px < 1:
            raise ValueError("faults: depth_patches must be >= 0 and depth_patch_px >= 1")
        if not 0.0 <= self.speed_step_fraction < 1.0:
            raise ValueError(f"faults.speed_step_fraction must be in [0, 1), got {self.speed_step_fraction}")
        if self.speed_step_sign not in (-1, 0, 1):
            raise ValueError(f"faults.speed_step_sign must be -1, 0 or 1, got {self.speed_step_sign}")
        if self.slide_m < 0.0:
            raise ValueError(f"faults.slide_m must be >= 0, got {self.slide_m}")
        if self.worker_kill_at_s >= 0.0 and not self.worker_kill_marker:
            raise ValueError("faults.worker_kill_at_s needs faults.worker_kill_marker (a file path)")

    @property
    def camera_faults(self) -> bool:
        """Whether any fault acts on the camera's frames."""
        return (
            self.frame_drop_p > 0.0
            or self.frame_late_p > 0.0
            or self.depth_patch_p > 0.0
            or self.registration_fail_p > 0.0
        )

    @property
    def segmenter_faults(self) -> bool:
        """Whether any fault acts on the segmenter's output."""
        return self.segment_miss_p > 0.0 or self.segment_split_p > 0.0

    @property
    def world_faults(self) -> bool:
        """Whether any fault acts on the belt, the objects or the process."""
        return self.speed_step_p > 0.0 or self.slide_p > 0.0 or self.worker_kill_at_s >= 0.0

    @property
    def active(self) -> bool:
        """Whether this table injects anything into an episode (``llm`` acts through the pre-screen)."""
        return self.camera_faults or self.segmenter_faults or self.world_faults
