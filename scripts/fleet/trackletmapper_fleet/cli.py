"""``trackletmapper-fleet``: ``run MANIFEST --out DIR [--address ray://…|auto|local]`` runs
the job on a Ray cluster; ``commands MANIFEST --out DIR`` prints the same job as shell
commands for one machine."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from . import graph, manifest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="trackletmapper-fleet", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name, help_ in (("run", "run the job on a Ray cluster"), ("commands", "print the job as commands for one machine")):
        p = sub.add_parser(name, help=help_)
        p.add_argument("manifest", type=Path)
        p.add_argument("--out", type=Path, required=True, help="output directory (maps, models, fleet/ report)")
        p.add_argument("--binary", help="the trackletmapper binary on every node (default: the manifest's, else PATH)")
        if name == "run":
            p.add_argument(
                "--address",
                default="local",
                help="ray://HOST:PORT (Ray Client), auto (the cluster this node belongs to), HOST:PORT (its GCS) or local (a cluster of this machine alone; the default)",
            )
            p.add_argument("--quiet", action="store_true", help="no progress lines")
    args = ap.parse_args(argv)
    try:
        m = manifest.load(args.manifest, args.binary)
    except manifest.ManifestError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.cmd == "commands":
        for c in graph.commands(graph.build(m, args.out), m.binary):
            print(shlex.join(c))
        return 0
    from . import runner

    try:
        rep = runner.run(m, args.out, args.address, progress=not args.quiet)
    except runner.TaskFailed as e:
        print(f"error: {e}\n(report: {args.out / 'fleet' / 'report.md'})", file=sys.stderr)
        return 1
    n = sum(v["ran"] for v in rep["stages"].values())
    s = sum(v["skipped"] for v in rep["stages"].values())
    r = sum(v["retries"] for v in rep["stages"].values())
    print(f"{n} tasks ran, {s} skipped (done before), {r} retried, in {rep['wall_s']:.1f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
