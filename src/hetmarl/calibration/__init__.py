"""Calibration: fit a scenario's friction, acceleration and control delay to a robot's log.

``log`` reads one robot's log (a CSV file or a ROS 2 bag) onto the simulator's time grid,
``replay`` runs that robot's commands through the scenario's own simulator for many candidate
parameter sets at once, and ``fit`` searches them for the best match (``hetmarl calibrate``,
``calibrate``; docs/calibration.md).

The names are imported when first asked for: the fit needs torch and VMAS, reading a log only numpy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hetmarl.calibration.fit import Calibration, calibrate
    from hetmarl.calibration.log import RobotLog, read_log

__all__ = ["Calibration", "RobotLog", "calibrate", "read_log"]


def __getattr__(name: str) -> Any:
    if name in ("Calibration", "calibrate"):
        from hetmarl.calibration import fit

        return getattr(fit, name)
    if name in ("RobotLog", "read_log"):
        from hetmarl.calibration import log

        return getattr(log, name)
    raise AttributeError(f"module 'hetmarl.calibration' has no attribute {name!r}")
