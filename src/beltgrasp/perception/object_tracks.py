"""The object tracks of one task cycle (dynamic grasping, step 5 of the method), by name.

One :class:`~beltgrasp.perception.object_tracking.ObjectTrack` per object on the belt, started from
its registration in the global view and the belt-speed estimate, sharing one
:class:`~beltgrasp.perception.object_track_config.ObjectTrackerConfig`.
"""

from __future__ import annotations

from collections.abc import Iterator

from numpy.typing import ArrayLike

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.planar import PlanarSymmetry
from beltgrasp.perception.object_track_config import ObjectTrackerConfig
from beltgrasp.perception.object_track_types import Measurement, PlanarEstimate, UpdateResult
from beltgrasp.perception.object_tracking import ObjectTrack


class ObjectTracks:
    """The tracks of the objects of one task cycle, by name, sharing one config.

    Args:
        config: the tracker's settings; the defaults when None.
    """

    def __init__(self, config: ObjectTrackerConfig | None = None) -> None:
        self._config = config if config is not None else ObjectTrackerConfig()
        self._tracks: dict[str, ObjectTrack] = {}

    @property
    def config(self) -> ObjectTrackerConfig:
        """The shared settings."""
        return self._config

    def create(
        self,
        name: str,
        t_s: float,
        T_world_object: ArrayLike,
        belt_velocity_m_s: float,
        symmetry: PlanarSymmetry = "none",
        velocity_std_m_s: float | None = None,
        replace: bool = False,
    ) -> ObjectTrack:
        """Start the track of ``name`` (see :meth:`ObjectTrack.init_from_observation`).

        Args:
            name: the object's name, unique in the cycle.
            t_s: time of the observation, s.
            T_world_object: (4, 4) its registered pose in the world frame.
            belt_velocity_m_s: belt speed along world +x, m/s.
            symmetry: how its yaw is observed.
            velocity_std_m_s: std of the belt speed estimate, m/s; the config's when None.
            replace: start afresh over an existing track of that name instead of raising.

        Raises:
            InputDataError: the name is taken (and ``replace`` is False), or the observation is bad.
        """
        if name in self._tracks and not replace:
            raise InputDataError(f"a track named {name!r} exists; pass replace=True to start it afresh")
        track = ObjectTrack.init_from_observation(
            t_s, T_world_object, belt_velocity_m_s, symmetry, self._config, velocity_std_m_s=velocity_std_m_s
        )
        self._tracks[name] = track
        return track

    def get(self, name: str) -> ObjectTrack:
        """The track of ``name``; raises :class:`InputDataError` naming the tracked objects if none."""
        if name not in self._tracks:
            raise InputDataError(f"no track named {name!r}; tracked: {sorted(self._tracks)}")
        return self._tracks[name]

    def remove(self, name: str) -> None:
        """Stop tracking ``name`` (grasped, or off the belt)."""
        self.get(name)
        del self._tracks[name]

    def update(self, name: str, t_s: float, measurement: Measurement) -> UpdateResult:
        """Update the track of ``name`` (see :meth:`ObjectTrack.update`)."""
        return self.get(name).update(t_s, measurement)

    def predict_all(self, t_s: float) -> dict[str, PlanarEstimate]:
        """Every track's estimate at ``t_s``, by name; no track changes."""
        return {name: track.predict(t_s) for name, track in self._tracks.items()}

    def __contains__(self, name: object) -> bool:
        return name in self._tracks

    def __len__(self) -> int:
        return len(self._tracks)

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._tracks))
