"""``hetmarl snd | typing``: how heterogeneous a trained team is, and whether a shared policy only
looks heterogeneous through behavioural typing (docs/heterogeneity.md).

The numbers come from ``hetmarl.analysis.snd`` and ``hetmarl.analysis.typing_diagnosis``, the
figures from ``hetmarl.plots``; each handler checks its output path first, so a typo fails before
the evaluation episodes are played.

``hetmarl taxonomy`` places a run, or a scenario alone, in the paper's classes (§2), with the
evidence per axis from ``hetmarl.analysis.taxonomy``; it draws nothing.
"""

from __future__ import annotations

import json


def _snd(args) -> int:
    from hetmarl.analysis.snd import measure_snd
    from hetmarl.plots import check_figure_path, plot_snd

    out = check_figure_path(args.out)
    result = measure_snd(args.run_dir, episodes=args.episodes, checkpoint=args.checkpoint, on=args.on)
    plot_snd(result, out)
    if args.json:
        print(json.dumps({"out": str(out), **result.summary()}))
        return 0
    print(f"{result.model} on {result.scenario} ({result.run}): SND {result.value:.4f} over {result.observations} team observations")
    dims = "; ".join(f"agent {i}: {', '.join(map(str, d)) or 'none'}" for i, d in enumerate(result.dimensions))
    print(f"on {result.basis} (--on {result.on}; action dimensions {dims})")
    print("pairwise d(i, j), mean W2 between the teams of copies of i and of j:")
    for i, row in enumerate(result.matrix):
        print(f"  agent {i}: " + " ".join(f"{d:.4f}" for d in row))
    print(f"wrote {out}")
    return 0


def _typing(args) -> int:
    from hetmarl.analysis.noise_sweep import parse_levels
    from hetmarl.analysis.typing_diagnosis import diagnose_typing
    from hetmarl.plots import check_figure_path, plot_typing

    out = check_figure_path(args.out)
    levels = parse_levels(args.levels)
    result = diagnose_typing(args.run_dir, args.episodes, levels, args.checkpoint, args.swap_step)
    plot_typing(result, out)
    if args.json:
        print(json.dumps({"out": str(out), **result.summary()}))
        return 0
    print(result.markdown())
    print(f"wrote {out}")
    return 0


def _taxonomy(args) -> int:
    from hetmarl.analysis.taxonomy import SND_FRACTION, taxonomy

    fraction = SND_FRACTION if args.snd_fraction is None else args.snd_fraction
    result = taxonomy(args.subject, episodes=args.episodes, snd_fraction=fraction, checkpoint=args.checkpoint)
    print(json.dumps(result.summary()) if args.json else result.report())
    return 0


def add_commands(sub) -> None:
    s = sub.add_parser("snd", help="System Neural Diversity of a run: how different its agents' networks are on the same inputs")
    s.add_argument("run_dir", metavar="RUN_DIR")
    s.add_argument("--episodes", type=int, default=20, help="seeded noise-free episodes the observations come from (default 20)")
    s.add_argument("--checkpoint", default="last", help="last, best or a checkpoint file")
    # The choices are hetmarl.models.diversity.SND_BASES; importing it here would load torch for --help.
    s.add_argument(
        "--on",
        choices=("policy", "world", "executed"),
        default="policy",
        help="what is compared: the policy's Gaussians (default), only the action dimensions that reach the world, "
        "or the executed (clamped) actions on those dimensions",
    )
    s.add_argument("--out", default="snd.png", help="heatmap of the pairwise distances (.png, .pdf, .svg)")
    s.add_argument("--json", action="store_true", help="one JSON object on stdout")
    s.set_defaults(func=_snd)

    t = sub.add_parser("typing", help="apparent heterogeneity vs SND, a role-swap test and role flips under noise")
    t.add_argument("run_dir", metavar="RUN_DIR")
    t.add_argument("--episodes", type=int, default=20, help="seeded episodes per measure (default 20)")
    t.add_argument("--levels", default="0:1:5", metavar="START:STOP:N", help="noise levels of the role-flip test (default 0:1:5)")
    t.add_argument("--swap-step", type=int, help="step at which two agents swap roles (default: mid-episode)")
    t.add_argument("--checkpoint", default="last", help="last, best or a checkpoint file")
    t.add_argument("--out", default="typing.png", help="figure file (.png, .pdf, .svg)")
    t.add_argument("--json", action="store_true", help="one JSON object on stdout")
    t.set_defaults(func=_typing)

    x = sub.add_parser("taxonomy", help="place a team in the paper's taxonomy (P, B; B_s or B_d) with the evidence per axis")
    x.add_argument("subject", metavar="RUN|SCENARIO", help="a run directory, or a scenario name for the physical and objective axes alone")
    x.add_argument("--episodes", type=int, default=20, help="seeded episodes of the SND and reward rollouts (default 20)")
    # The default lives in hetmarl.analysis.taxonomy; importing it here would load torch for --help.
    x.add_argument("--snd-fraction", type=float, help="B when SND exceeds this fraction of the action range (default 0.01)")
    x.add_argument("--checkpoint", default="last", help="last, best or a checkpoint file (a run only)")
    x.add_argument("--json", action="store_true", help="one JSON object on stdout")
    x.set_defaults(func=_taxonomy)
