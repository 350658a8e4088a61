"""Commands that study trained runs and orchestrate many of them (paper §6-§7).

Each ``add_*`` function registers its sub-commands on the ``hetmarl`` parser.
"""

from __future__ import annotations


def add_experiment_commands(sub) -> None:
    """Register the analysis, sweep and reproduce commands."""
    from hetmarl.cli_analysis import add_analysis_commands

    add_analysis_commands(sub)
    from hetmarl.cli_sweep import add_sweep_commands

    add_sweep_commands(sub)
    from hetmarl.cli_reproduce import add_reproduce_commands

    add_reproduce_commands(sub)
