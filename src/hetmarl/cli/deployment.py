"""``hetmarl export``: a trained run as per-robot ONNX files (docs/deployment.md)."""

from __future__ import annotations


def _export(args) -> int:
    from hetmarl.deploy import export_run

    result = export_run(args.run_dir, args.out, args.checkpoint, args.overwrite)
    m = result.manifest
    comm = m["communication"]
    talk = f"messages of {m['message']['dim']} floats, {comm['aggregation']} aggregation" if comm["used"] else "no communication"
    print(
        f"exported {m['scenario']}/{m['model']['family']} iteration {m['source']['iteration']} ({m['source']['checkpoint']}): "
        f"{m['n_agents']} robots, {talk}, opset {m['opset']}"
    )
    print(f"wrote {result.out}")
    return 0


def add_commands(sub) -> None:
    x = sub.add_parser("export", help="write each robot's networks as ONNX files with a manifest, for deployment")
    x.add_argument("run_dir")
    x.add_argument("--out", required=True, metavar="DIR", help="directory to create (refused if it exists and is not empty)")
    x.add_argument("--checkpoint", default="last", help="last, best or a checkpoint file")
    x.add_argument("--overwrite", action="store_true", help="replace an existing DIR")
    x.set_defaults(func=_export)
