"""``hetmarl`` command line: the parser, one module per command group, and the one-line errors.

| module                    | commands                                                        |
|---------------------------|-----------------------------------------------------------------|
| ``cli.running``           | train, eval, render, scenarios                                  |
| ``cli.study``             | vector-field, noise-sweep, plot-training, deploy, plot-training-noise |
| ``cli.experiments``       | sweep, reproduce                                                |
| ``cli.deployment``        | export                                                          |
| ``cli.heterogeneity``     | snd, typing, taxonomy                                           |
| ``cli.robots``            | robot, sim-plant, deploy-local                                  |
| ``cli.calibration``       | calibrate                                                       |

Every user error ends as one line on stderr and exit status 2 (Ctrl-C during training: 130,
after saving the last completed iteration; a Ctrl-C anywhere else, even while the parser imports
its modules, is one line and 130 too, without a traceback). Each group imports its heavy modules (torch, VMAS)
inside its handlers, so ``hetmarl --help`` and a usage error stay fast.
"""

from __future__ import annotations

import argparse
import sys

from hetmarl.errors import HetmarlError

COMMAND_GROUPS = ("running", "study", "experiments", "deployment", "heterogeneity", "robots", "calibration")


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from hetmarl.cli import calibration, deployment, experiments, heterogeneity, robots, running, study

    p = Parser(prog="hetmarl", description="Train and study heterogeneous multi-robot teams (GPPO / HetGPPO on VMAS).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for group in (running, study, experiments, deployment, heterogeneity, robots, calibration):
        group.add_commands(sub)
    return p


INTERRUPTED = 130
"""Exit status after a Ctrl-C (128 + SIGINT, the shell's convention)."""


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as stop:  # usage errors (already printed as one line) and --help
            return int(stop.code or 0)
        try:
            return args.func(args)
        except HetmarlError as err:
            print(f"hetmarl: error: {err}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        print("hetmarl: interrupted", file=sys.stderr)
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
