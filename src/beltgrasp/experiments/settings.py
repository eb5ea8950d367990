"""Settings: the one config every command reads (``--config FILE.toml``), one table per part.

The layout is the same for ``scene``, ``run``, ``plan``, ``match``, ``speed`` and ``experiment ...``::

    [cell]                 # the layout every stage plans against (beltgrasp.cell.Cell)
    p0_x_m = 0.0
    gripper = "robotiq_2f140"
    [cell.belt]            # width_m, top_z_m, center_y_m, upstream_x_m, downstream_x_m, speed_m_s, ...
    [cell.box]
    [camera]               # the twin's wrist camera and depth model
    [arm]                  # home pose, speed_fraction, accel_rad_s2 (every planned motion keeps them)
    [arm.dh_calibration]   # the twin arm's link-length corrections (the real one's: [real.arm])
    [sim]                  # physics
    [clock]                # compute_time_scale, time_measure
    [pipeline]             # the task cycle; one sub-table per stage: [pipeline.static], [pipeline.speed], ...
    [episode]              # what an episode records
    [faults]               # faults injected into the twin's episodes (beltgrasp.experiments.faults)

An unknown key anywhere is an error that names it (:mod:`beltgrasp.config`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from beltgrasp.cell import Cell
from beltgrasp.config import load_toml, replace_from_dict
from beltgrasp.experiments.faults import FaultsConfig
from beltgrasp.hardware.cell_world import RealCellConfig
from beltgrasp.pipeline import PipelineConfig
from beltgrasp.world.clock import ClockConfig
from beltgrasp.world.config import ArmConfig, CameraConfig, SimConfig, WorkcellConfig


@dataclass(frozen=True)
class EpisodeRecording:
    """What an episode writes besides its record, and what it does before the belt starts.

    Attributes:
        record_video: write the episode's video.
        video_name: file name of the video (.mp4 or .gif).
        settle_after_release_s: time for a released object to land before it is judged.
        prepare_database: prepare every database model before the world exists
            (:func:`beltgrasp.pipeline.prepare.prepare_database`), so the clock charges only per-object
            work; off only to measure the cold start it saves (``benchmarks/cold_start.py``).
    """

    record_video: bool = True
    video_name: str = "episode.mp4"
    settle_after_release_s: float = 0.8
    prepare_database: bool = True

    def __post_init__(self) -> None:
        if not self.video_name.endswith((".mp4", ".gif")):
            raise ValueError("video_name must end in .mp4 or .gif")
        if self.settle_after_release_s < 0.0:
            raise ValueError("settle_after_release_s must be non-negative")


@dataclass(frozen=True)
class Settings:
    """Everything a command needs: the cell, the twin, the pipeline and the episode's recording.

    Attributes:
        cell: the layout (belt, box, ``p_0``, gripper), shared by the twin and every stage.
        camera: the twin's wrist camera.
        arm: the arm's home pose and motion limits.
        sim: physics settings.
        clock: the world clock.
        pipeline: the task cycle's stages.
        episode: what an episode records.
        faults: faults injected into an episode in the twin (none by default).
        segmenter: what segments the twin's frames: "sim" (the simulator's ids, exact masks) or
            "geometric" (:class:`~beltgrasp.perception.geometric_segmenter.GeometricSegmenter`, from
            RGB-D alone, as on the real cell; the judge still learns which true object each piece is).
        real: the real cell's devices (``beltgrasp run --world real``); its layout is ``cell``'s, and
            its arm's limits and home are ``arm``'s, the same the twin is built from.
    """

    cell: Cell = field(default_factory=Cell)
    camera: CameraConfig = field(default_factory=CameraConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    episode: EpisodeRecording = field(default_factory=EpisodeRecording)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    segmenter: Literal["sim", "geometric"] = "sim"
    real: RealCellConfig = field(default_factory=RealCellConfig)

    @property
    def workcell(self) -> WorkcellConfig:
        """The simulated cell built from these settings."""
        return WorkcellConfig(
            cell=self.cell, camera=self.camera, arm=self.arm, sim=self.sim, clock=self.clock
        )

    def with_overrides(self, data: dict[str, Any]) -> Settings:
        """A copy with the nested fields in ``data`` replaced (unknown keys raise ConfigError)."""
        return replace_from_dict(self, data) if data else self


def load_settings(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Settings:
    """The defaults, then the TOML file at ``path`` (if any), then ``overrides`` (nested tables).

    Raises:
        ConfigError: a missing or malformed file, an unknown key (named in full) or a bad value.
    """
    settings = Settings()
    if path is not None:
        settings = settings.with_overrides(load_toml(path))
    return settings.with_overrides(overrides or {})
