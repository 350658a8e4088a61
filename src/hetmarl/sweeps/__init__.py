"""Sweeps: a grid of trainings from one YAML file, on worker processes or Ray, resumable.

``spec`` reads and checks the file and expands it into runs; ``backends`` trains runs on local
worker processes or Ray; ``engine`` runs a sweep and writes its record and summary. Imports run
one way: engine -> backends -> spec.
"""

from hetmarl.sweeps.engine import run_sweep, summary_csv
from hetmarl.sweeps.spec import RunOutcome, RunSpec, SweepSpec, config_difference, default_out_dir, expand, finished_outcome, load_sweep

__all__ = [
    "RunOutcome",
    "RunSpec",
    "SweepSpec",
    "config_difference",
    "default_out_dir",
    "expand",
    "finished_outcome",
    "load_sweep",
    "run_sweep",
    "summary_csv",
]
