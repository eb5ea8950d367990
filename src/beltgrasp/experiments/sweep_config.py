"""What a sweep runs: :class:`SweepConfig` (validated once, frozen) and the named presets of the CLI.

A sweep is the episode list speed x pattern x clutter set x arrangement x object family, all with one
pre-screener and seed. The object families are the built-in one (parametric novel objects, ids
``P1-C1-A1``) and the real-scan one (scaled real scans, ids ``real-P1-C1-A1``); each runs against its
own database (:meth:`SweepConfig.database_of`), so one sweep gives both tables side by side. Every
field is checked when the config is made, so a bad selection fails in the parent before anything is
written or any worker starts.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from beltgrasp.errors import ConfigError
from beltgrasp.experiments.metrics import EXECUTIONS, default_targets, speed_label
from beltgrasp.matching.prescreen import PRESCREEN_KINDS
from beltgrasp.objects.database import BUILTIN_SPEC, YCB_AUTO_SPEC
from beltgrasp.objects.real_scans import OBJECT_FAMILIES
from beltgrasp.objects.scenarios import ARRANGEMENTS, CLUTTERS, PATTERNS

PRESCREENS = PRESCREEN_KINDS
"""Pre-screener kinds a sweep can run ("offline", "llm", "none"); one kind per sweep folder."""


@dataclass(frozen=True)
class SweepConfig:
    """A sweep's settings (the ``experiment table1/ablation/speed-study`` flags, checked).

    Attributes:
        speeds_cm_s: belt speeds in [cm/s], each finite and > 0, no two equal to 1e-3 cm/s.
        patterns: pattern ids, a subset of P1-P3.
        clutters: clutter set ids, a subset of C1-C5.
        arrangements: arrangement ids, a subset of A1-A10.
        prescreen: pre-screener kind, one of :data:`PRESCREENS` (one kind per sweep folder).
        workers: worker processes (>= 1); None is one per core. With ``ray_address``: tasks in
            flight, None is the cluster's CPU count.
        ray_address: run the episodes as Ray tasks on this existing cluster instead of a local pool
            (needs ``pip install 'beltgrasp[ray]'``, beltgrasp on every node and the sweep folder on a
            filesystem the nodes share for the per-episode files).
        database: object database spec, "builtin" or a YCB folder, for every family that
            ``databases`` does not name; left at "builtin", the real-scan family uses "ycb" (the
            YCB folder found beside the checkout), since it takes its scans from its database.
        objects: the object families to run (:data:`beltgrasp.objects.real_scans.OBJECT_FAMILIES`:
            "builtin", "real"), each a full set of episodes side by side in the tables.
        databases: a database spec per family, overriding ``database`` (e.g. ``{"real": "/data/ycb"}``).
        seed: episode seed (>= 0).
        videos: record videos of the first this many episodes of the list (>= 0; rendering a video
            costs as much as the physics).
        targets: objects targeted per episode (>= 1); None is :func:`default_targets` of the speed.
        config_overrides: nested overrides of :class:`beltgrasp.experiments.settings.Settings`
            (e.g. ``{"clock": {"time_measure": "process"}}``); unknown keys are an error.
            Deep-copied, so changing the caller's dict later changes nothing.
        retry_crashed: on resume, run again the episodes whose latest record is a crash (their new
            record is appended and wins, as :func:`beltgrasp.experiments.metrics.latest_records` reads).
        executions: how grasps are executed, each a full set of episodes side by side in the tables
            (:data:`beltgrasp.experiments.metrics.EXECUTIONS`: "closed", ours, and "paper").

    Raises:
        ConfigError: on any invalid field, naming it and saying what is accepted.
    """

    speeds_cm_s: tuple[float, ...] = (5.5, 11.0)
    patterns: tuple[str, ...] = PATTERNS
    clutters: tuple[str, ...] = CLUTTERS
    arrangements: tuple[str, ...] = ARRANGEMENTS
    prescreen: str = "offline"
    workers: int | None = None
    ray_address: str | None = None
    database: str = "builtin"
    seed: int = 0
    videos: int = 3
    targets: int | None = None
    config_overrides: Mapping[str, Any] = field(default_factory=dict)
    retry_crashed: bool = False
    executions: tuple[str, ...] = ("closed",)
    objects: tuple[str, ...] = ("builtin",)
    databases: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalise the fields once, here
        set_(self, "speeds_cm_s", _speeds(self.speeds_cm_s))
        set_(self, "patterns", _ids("patterns", self.patterns, PATTERNS))
        set_(self, "clutters", _ids("clutters", self.clutters, CLUTTERS))
        set_(self, "arrangements", _ids("arrangements", self.arrangements, ARRANGEMENTS))
        executions = tuple(dict.fromkeys(str(e) for e in self.executions))
        if not executions or any(e not in EXECUTIONS for e in executions):
            raise ConfigError(
                f"executions must be some of {', '.join(EXECUTIONS)}, got {list(self.executions)!r}"
            )
        set_(self, "executions", executions)
        if self.prescreen not in PRESCREENS:
            raise ConfigError(
                f"unknown pre-screener '{self.prescreen}': choose one of {', '.join(PRESCREENS)}"
            )
        _check_count("workers", self.workers, minimum=1, optional=True)
        _check_count("seed", self.seed, minimum=0)
        _check_count("videos", self.videos, minimum=0)
        _check_count("targets", self.targets, minimum=1, optional=True)
        if self.ray_address is not None and (not isinstance(self.ray_address, str) or not self.ray_address):
            raise ConfigError(f"ray_address must be a non-empty address or None, got {self.ray_address!r}")
        if not isinstance(self.database, str) or not self.database:
            raise ConfigError(f"database must be 'builtin' or a YCB folder, got {self.database!r}")
        if isinstance(self.objects, str):
            raise ConfigError(f"objects must be a list of families, got the string {self.objects!r}")
        objects = tuple(dict.fromkeys(str(o) for o in self.objects))
        if not objects or any(o not in OBJECT_FAMILIES for o in objects):
            raise ConfigError(
                f"objects must be some of {', '.join(OBJECT_FAMILIES)}, got {list(self.objects)!r}"
            )
        set_(self, "objects", objects)
        if not isinstance(self.databases, Mapping):
            raise ConfigError(f"databases must map a family to a database spec, got {self.databases!r}")
        databases = {str(k): str(v) for k, v in self.databases.items()}
        bad = sorted(set(databases) - set(OBJECT_FAMILIES))
        if bad or any(not v for v in databases.values()):
            raise ConfigError(
                f"databases maps families ({', '.join(OBJECT_FAMILIES)}) to 'builtin' or a YCB folder, "
                f"got {dict(self.databases)!r}"
            )
        set_(self, "databases", databases)
        if not isinstance(self.config_overrides, Mapping):
            raise ConfigError(
                f"config_overrides must be a nested mapping of Settings fields, got "
                f"{type(self.config_overrides).__name__}"
            )
        set_(self, "config_overrides", copy.deepcopy(dict(self.config_overrides)))
        if self.config_overrides:
            # fail here, in the parent, on an unknown key rather than in every worker
            from beltgrasp.experiments.pool import episode_config

            episode_config(self.config_overrides, self.prescreen)

    @property
    def episodes(self) -> int:
        """Episodes in the sweep."""
        per_execution = (
            len(self.speeds_cm_s) * len(self.patterns) * len(self.clutters) * len(self.arrangements)
        )
        return per_execution * len(self.executions) * len(self.objects)

    def database_of(self, family: str) -> str:
        """The database spec a family's episodes match against (see ``database`` and ``databases``)."""
        if family in self.databases:
            return self.databases[family]
        if family == "real" and self.database == BUILTIN_SPEC:
            return YCB_AUTO_SPEC
        return self.database

    def targets_at(self, speed_cm_s: float) -> int:
        """Objects targeted per episode at ``speed_cm_s``."""
        return self.targets if self.targets is not None else default_targets(speed_cm_s)


def _speeds(values: Sequence[float]) -> tuple[float, ...]:
    try:
        speeds = tuple(float(v) for v in values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"speeds_cm_s must be numbers in cm/s, got {values!r}") from exc
    if not speeds:
        raise ConfigError("speeds_cm_s is empty: give at least one belt speed in cm/s, e.g. 5.5,11")
    bad = [s for s in speeds if not (math.isfinite(s) and s > 0.0)]
    if bad:
        raise ConfigError(f"speeds_cm_s must be finite and positive (cm/s), got {bad} in {list(speeds)}")
    labels = [speed_label(s) for s in speeds]
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        raise ConfigError(f"speeds_cm_s repeats {', '.join(repeated)} cm/s: list each speed once")
    return speeds


def _ids(name: str, values: Sequence[str], known: tuple[str, ...]) -> tuple[str, ...]:
    if isinstance(values, str):
        raise ConfigError(f"{name} must be a list of ids like {known[0]}, got the string {values!r}")
    ids = tuple(values)
    if not ids:
        raise ConfigError(f"{name} is empty: select at least one of {known[0]}-{known[-1]}")
    unknown = [v for v in ids if v not in known]
    if unknown:
        raise ConfigError(f"unknown {name} {unknown}: choose among {known[0]}-{known[-1]}")
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{name} {list(ids)} lists an id twice: list each once")
    return ids


def _check_count(name: str, value: int | None, minimum: int, optional: bool = False) -> None:
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
