"""Deployment: a trained team cut into one network per robot, exported to ONNX, and run.

``robot`` builds each robot's two modules (its message, its policy) from the team model,
``export`` writes them with a manifest (``hetmarl export``), ``runtime`` runs an export with
onnxruntime as the robots would. ``robot_process`` runs one robot as its own process over a
``transport`` (``hetmarl robot``), ``plant`` is the simulator in the loop (``hetmarl sim-plant``)
and ``local`` starts both on one machine (``hetmarl deploy-local``). docs/deployment.md describes
the files and the messages on the wire. Fitting the simulator to a robot's log is
``hetmarl.calibration``'s (``hetmarl calibrate``; docs/calibration.md).

The export names are imported when first asked for: ``export`` needs torch, and a robot process,
which needs only numpy, onnxruntime and zenoh, then starts in a fraction of a second.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hetmarl.deploy.runtime import Robot, load_export, load_robot, neighbours, team_step

if TYPE_CHECKING:
    from hetmarl.deploy.export import EXPORTABLE, ExportResult, export_run

__all__ = ["EXPORTABLE", "ExportResult", "Robot", "export_run", "load_export", "load_robot", "neighbours", "team_step"]


def __getattr__(name: str) -> Any:
    if name in ("EXPORTABLE", "ExportResult", "export_run"):
        from hetmarl.deploy import export

        return getattr(export, name)
    raise AttributeError(f"module 'hetmarl.deploy' has no attribute {name!r}")
