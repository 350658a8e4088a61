"""Deployment: a trained team cut into one network per robot, exported to ONNX, and run.

``robot`` builds each robot's two modules (its message, its policy) from the team model,
``export`` writes them with a manifest (``hetmarl export``), ``runtime`` runs an export with
onnxruntime as the robots would. ``robot_process`` runs one robot as its own process over a
``transport`` (``hetmarl robot``), ``plant`` is the simulator in the loop (``hetmarl sim-plant``)
and ``local`` starts both on one machine (``hetmarl deploy-local``). docs/deployment.md describes
the files and the messages on the wire. ``calibrate`` (with ``calib_log`` and ``calib_sim``) fits
the simulator's friction, acceleration and delay to a robot's log (``hetmarl calibrate``,
``calibrate.calibrate``; docs/calibration.md).

The export names are imported when first asked for: ``export`` needs torch, and a robot process,
which needs only numpy, onnxruntime and zenoh, then starts in a fraction of a second.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hetmarl.deploy.runtime import Robot, load_export, load_robot, neighbours, team_step

if TYPE_CHECKING:
    from hetmarl.deploy.calib_log import RobotLog, read_log
    from hetmarl.deploy.calibrate import Calibration
    from hetmarl.deploy.export import EXPORTABLE, ExportResult, export_run

__all__ = ["EXPORTABLE", "Calibration", "ExportResult", "Robot", "RobotLog", "export_run", "load_export", "load_robot"]
__all__ += ["neighbours", "read_log", "team_step"]


def __getattr__(name: str) -> Any:
    if name in ("EXPORTABLE", "ExportResult", "export_run"):
        from hetmarl.deploy import export

        return getattr(export, name)
    if name == "Calibration":  # the fit itself is hetmarl.deploy.calibrate.calibrate
        from hetmarl.deploy.calibrate import Calibration

        return Calibration
    if name in ("RobotLog", "read_log"):
        from hetmarl.deploy import calib_log

        return getattr(calib_log, name)
    raise AttributeError(f"module 'hetmarl.deploy' has no attribute {name!r}")
