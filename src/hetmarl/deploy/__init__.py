"""Deployment: a trained team cut into one network per robot, exported to ONNX.

``robot`` builds each robot's two modules (its message, its policy) from the team model,
``export`` writes them with a manifest (``hetmarl export``), ``runtime`` runs an export with
onnxruntime as the robots would. docs/deployment.md describes the format.
"""

from hetmarl.deploy.export import EXPORTABLE, ExportResult, export_run
from hetmarl.deploy.runtime import Robot, load_export, neighbours, team_step

__all__ = ["EXPORTABLE", "ExportResult", "Robot", "export_run", "load_export", "neighbours", "team_step"]
