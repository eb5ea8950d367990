"""beltgrasp: adaptive grasping of moving objects in dense clutter on a conveyor belt.

Implements Chen, Kiyokawa, Wan, Harada, "Adaptive Grasping of Moving Objects in Dense Clutter via
Global-to-Local Detection and Static-to-Dynamic Planning", against a MuJoCo twin of the workcell
(``beltgrasp.world``) or real hardware (``beltgrasp.hardware``) through the protocols in
``beltgrasp.interfaces``.
"""

from beltgrasp.errors import (
    BeltgraspError,
    ConfigError,
    InputDataError,
    MissingDependencyError,
    ServiceUnavailableError,
)

__version__ = "0.1.0"

__all__ = [
    "BeltgraspError",
    "ConfigError",
    "InputDataError",
    "MissingDependencyError",
    "ServiceUnavailableError",
    "__version__",
]
