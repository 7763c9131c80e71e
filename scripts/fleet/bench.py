"""The fleet's overhead on one machine (docs/BENCHMARKS.md, "Fleet").

1. A world's runs through detect-free annotate (two variants), map (labels) and
   reproject, by hand with the single-machine commands (each over every recording, all
   cores), then by ``trackletmapper-fleet run`` (a Ray cluster of this machine): wall
   time of each, ``ROUNDS`` (3) rounds alternating the two, the median ratio; the
   fleet's per-stage task-seconds.
   The fleet runs twice: on a running cluster (the fleet's case; ``fleet_s``) and with
   ``--address local``, whose Ray start-up counts (``fleet_local_s``).
2. Ray's per-task cost: ``execute`` of ``/bin/true``, one task at a time, against the
   same subprocess run directly: the scheduling overhead per task in ms.

Run in a network namespace (Ray on 127.0.0.1):
    unshare -n sh -c 'ip link set lo up; exec .venv/bin/python scripts/fleet/bench.py WORLD'
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BIN = os.environ.get("TRACKLETMAPPER_BIN", str(REPO / "target/release/trackletmapper"))
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
ROUNDS = int(os.environ.get("ROUNDS", "3"))


def timed(argv, **kw) -> float:
    t = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, **kw)
    return time.perf_counter() - t


def main(world: str) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="fleet-bench-"))
    subprocess.run([BIN, "synth", "--world", world, "--out", tmp / "pristine", "--quiet"], check=True, stdout=subprocess.DEVNULL)
    runs = sorted(p.name for p in (tmp / "pristine").iterdir() if (p / "calibration.toml").is_file())
    frames = sum(
        sum(1 for line in (tmp / "pristine" / r / "camera/timestamps.txt").read_text().splitlines() if line and line[0] != "#")
        for r in runs
    )

    # By hand: each stage one command over every recording.
    def by_hand() -> dict[str, float]:
        shutil.rmtree(tmp / "hand", ignore_errors=True)
        shutil.rmtree(tmp / "hand-map", ignore_errors=True)
        shutil.copytree(tmp / "pristine", tmp / "hand")
        recs = [str(tmp / "hand" / r) for r in runs]
        t = {
            "annotate": timed([BIN, "annotate", *recs, "--variant", "d0,ego", "--quiet"]),
            "map": timed([BIN, "map", *recs, "--labels", "annotation/d0", "--out", tmp / "hand-map", "--quiet"]),
        }
        t["reproject"] = timed([BIN, "reproject", "--map", tmp / "hand-map", *recs, "--quiet"])
        return t

    # The fleet: the same stages, as tasks on this machine's Ray cluster, once on a
    # running cluster (as on a fleet's) and once with `--address local`, which starts one.
    import ray

    from trackletmapper_fleet import runner

    manifest = '[annotate]\nvariants = ["d0", "ego"]\n' + "".join(
        f'[[recordings]]\npath = "fleet/{r}"\narea = "bench"\n' for r in runs
    )
    (tmp / "manifest.toml").write_text(manifest)

    def fleet(address: str) -> float:
        shutil.rmtree(tmp / "fleet", ignore_errors=True)
        shutil.rmtree(tmp / "fleet-out", ignore_errors=True)
        shutil.copytree(tmp / "pristine", tmp / "fleet")
        return timed(
            [sys.executable, "-m", "trackletmapper_fleet", "run", tmp / "manifest.toml", "--out", tmp / "fleet-out",
             "--binary", BIN, "--address", address, "--quiet"]
        )

    fleet_local_s = fleet("local")
    ctx = ray.init(include_dashboard=False, log_to_driver=False)
    # Rounds alternate by hand and fleet, so that the machine's slow and fast minutes
    # fall on both; the ratio is the median of the rounds'.
    rounds = []
    for _ in range(ROUNDS):
        hand = by_hand()
        rounds.append((hand, fleet(ctx.address_info["gcs_address"])))
    ratios = sorted(f / sum(h.values()) for h, f in rounds)
    hand, fleet_s = rounds[-1]
    hand_s = sum(hand.values())
    rep = json.loads((tmp / "fleet-out/fleet/report.json").read_text())
    stages = {s: round(v["task_s"], 2) for s, v in rep["stages"].items()}

    # Per-task overhead: a task that runs /bin/true, one at a time, against /bin/true.
    spec = {"id": "noop", "argv": ["true"], "key": "k", "binary": "/bin/true", "fleet": str(tmp / "overhead"),
            "marker": "noop.json", "env": {}}
    ray.get(runner.execute.remote(spec))  # a worker up
    n = 50
    t = time.perf_counter()
    for _ in range(n):
        ray.get(runner.execute.remote(spec))
    per_task = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for _ in range(n):
        subprocess.run(["/bin/true"], check=True)
    direct = (time.perf_counter() - t) / n
    ray.shutdown()

    out = {
        "world": world,
        "recordings": len(runs),
        "frames": frames,
        "cpus": os.cpu_count(),
        "rounds": [{"hand_s": round(sum(h.values()), 2), "fleet_s": round(f, 2)} for h, f in rounds],
        "ratio_median": round(ratios[len(ratios) // 2], 3),
        "ratio_range": [round(ratios[0], 3), round(ratios[-1], 3)],
        "last_round_hand_s": {k: round(v, 2) for k, v in hand.items()},
        "fleet_local_s": round(fleet_local_s, 2),
        "ratio_local": round(fleet_local_s / hand_s, 3),
        "fleet_task_s": stages,
        "tasks": len(rep["tasks"]),
        "per_task_overhead_ms": round(1000 * (per_task - direct), 1),
        "per_task_ms": round(1000 * per_task, 1),
    }
    print(json.dumps(out, indent=1))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(REPO / "worlds/small.toml"))
