"""The exception hierarchy: one root, a few specific kinds, each message says what to do."""

from __future__ import annotations


class BeltgraspError(Exception):
    """Root of every error beltgrasp raises on purpose."""


class ConfigError(BeltgraspError, ValueError):
    """A configuration value or key is wrong (unknown key, wrong type, out of range)."""


class InputDataError(BeltgraspError, ValueError):
    """Input data is missing or broken: a mesh file, a scenario id, a camera frame."""


class MissingDependencyError(BeltgraspError, ImportError):
    """An optional dependency is not installed."""

    def __init__(self, package: str, extra: str, purpose: str) -> None:
        super().__init__(
            f"{purpose} needs the optional package '{package}', which is not installed. "
            f"Install it with: pip install 'beltgrasp[{extra}]'"
        )
        self.package = package
        self.extra = extra


class ServiceUnavailableError(BeltgraspError, ConnectionError):
    """A service (an LLM endpoint, a robot controller) did not answer or answered nonsense."""


class ArmStoppedError(BeltgraspError, RuntimeError):
    """The arm stopped on its own: a protective stop (a contact force above the safety limit) or a fault.

    The arm holds still and refuses motions until :meth:`clear_fault` is called on it (on a UR,
    unlocking the protective stop). ``details`` says what happened: the force, the robot part, the
    world time.
    """

    def __init__(
        self, message: str, reason: str = "protective_stop", details: dict[str, object] | None = None
    ):
        super().__init__(message)
        self.reason = reason
        self.details = dict(details or {})


class SafetyEnvelopeError(BeltgraspError, ValueError):
    """A motion would leave the cell's safety envelope (workspace, speed caps, height above the belt).

    It is refused before anything is sent to the arm. ``details`` names the check, the time into the
    motion, the value and the limit.
    """

    def __init__(self, message: str, details: dict[str, object] | None = None):
        super().__init__(message)
        self.details = dict(details or {})
