#!/usr/bin/env python3
"""Judge a training configuration by one figure: N seeds, held-out and cross-city mIoU.

    scripts/bench_train.py --out DIR --train REC... --val REC... [--cross REC...]
                           [--seeds 7 8 9] [--bin target/release/trackletmapper]
                           [-- TRAIN_ARGS...]

Each seed trains `trackletmapper train TRAIN... --val VAL... --seed S TRAIN_ARGS` into
DIR/seed-S.onnx, then `trackletmapper eval` grades it at full resolution on every --val
recording (home) and every --cross recording (another city). The confusion matrices of a
group are pooled over its recordings (every pixel counts once, as in `eval`), so a short
run weighs less than a long one. It prints, and writes to DIR/bench.md and DIR/bench.json,
each seed's per-class IoU, mIoU, training wall time, CPU use and peak memory, and the mean
with the sample standard deviation and the range over the seeds.

A seed whose model and sidecar already exist is not retrained (rerun after an interruption,
or add seeds); delete DIR to start over. Only the standard library is used.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

CLASSES = ["obstacle", "road", "pedestrian", "crossing"]


def pooled_iou(counts: list[list[list[int]]]) -> list[float]:
    """Per-class IoU (%) of the sum of confusion matrices (truth × prediction)."""
    n = len(CLASSES)
    total = [[sum(c[i][j] for c in counts) for j in range(n)] for i in range(n)]
    ious = []
    for k in range(n):
        tp = total[k][k]
        union = sum(total[k]) + sum(row[k] for row in total) - tp
        ious.append(100.0 * tp / union if union else float("nan"))
    return ious


def spread(values: list[float]) -> dict:
    """Mean, sample standard deviation (0 for one value) and range."""
    return {
        "mean": statistics.fmean(values),
        "std": statistics.stdev(values) if len(values) > 1 else 0.0,
        "min": min(values),
        "max": max(values),
    }


def run_measured(cmd: list[str], log: Path) -> dict:
    """Run `cmd` with its output in `log`; wall seconds, CPU seconds and peak RSS (MiB)."""
    start = time.monotonic()
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - start
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        sys.exit(f"{' '.join(cmd)} failed with exit code {code}; its output is in {log}")
    return {
        "wall_s": wall,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_rss_mib": usage.ru_maxrss / 1024.0,
    }


def recording_label(path: str) -> str:
    """A directory name for a recording's evaluation: its last two path components."""
    parts = Path(path).resolve().parts[-2:]
    return "-".join(parts)


def evaluate(binary: str, model: Path, recordings: list[str], dest: Path) -> list[list[list[int]]]:
    """The confusion matrix of `model` on each recording (`trackletmapper eval --out`)."""
    counts = []
    for rec in recordings:
        out = dest / recording_label(rec)
        eval_json = out / "eval.json"
        if not eval_json.exists():
            cmd = [binary, "eval", rec, "--model", str(model), "--out", str(out), "--quiet"]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        images = json.loads(eval_json.read_text())["images"]
        (result,) = images.values()
        counts.append(result["confusion"]["counts"])
    return counts


def bench_seed(args: argparse.Namespace, seed: int) -> dict:
    model = args.out / f"seed-{seed}.onnx"
    sidecar = model.with_suffix(".json")
    timing_file = args.out / f"seed-{seed}.timing.json"
    if not (model.exists() and sidecar.exists() and timing_file.exists()):
        cmd = [args.bin, "train", *args.train, "--val", *args.val, "--seed", str(seed),
               "--out", str(model), "--quiet", *args.train_args]
        print(f"seed {seed}: {' '.join(cmd)}", file=sys.stderr, flush=True)
        timing = run_measured(cmd, args.out / f"seed-{seed}.log")
        timing["cpu_utilisation"] = timing["cpu_s"] / timing["wall_s"] / (os.cpu_count() or 1)
        timing_file.write_text(json.dumps(timing, indent=2))
    timing = json.loads(timing_file.read_text())
    row = {"seed": seed, "model": str(model), **timing}
    for group, recordings in (("home", args.val), ("cross", args.cross)):
        if recordings:
            ious = pooled_iou(evaluate(args.bin, model, recordings, args.out / f"seed-{seed}"))
            row[group] = {"iou": dict(zip(CLASSES, ious)), "miou": statistics.fmean(ious)}
    if "cross" in row:
        row["gap"] = row["home"]["miou"] - row["cross"]["miou"]
    return row


def summarise(rows: list[dict]) -> dict:
    summary = {}
    for key in ("wall_s", "cpu_utilisation", "peak_rss_mib", "gap"):
        if all(key in r for r in rows):
            summary[key] = spread([r[key] for r in rows])
    for group in ("home", "cross"):
        if all(group in r for r in rows):
            summary[group] = {"miou": spread([r[group]["miou"] for r in rows])}
            for c in CLASSES:
                summary[group][c] = spread([r[group]["iou"][c] for r in rows])
    return summary


def markdown(rows: list[dict], summary: dict) -> str:
    groups = [g for g in ("home", "cross") if g in summary]
    head = ["seed"]
    for g in groups:
        head += [f"{g} {c}" for c in CLASSES] + [f"{g} mIoU"]
    head += (["gap"] if "gap" in summary else []) + ["train s", "CPU %", "RSS MiB"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]

    def cells(get) -> list[str]:
        out = []
        for g in groups:
            out += [get(g, c) for c in CLASSES] + [get(g, "miou")]
        return out

    for r in rows:
        value = lambda g, c: f"{(r[g]['miou'] if c == 'miou' else r[g]['iou'][c]):.1f}"
        tail = ([f"{r['gap']:.1f}"] if "gap" in r else []) + [
            f"{r['wall_s']:.0f}", f"{100 * r['cpu_utilisation']:.0f}", f"{r['peak_rss_mib']:.0f}"]
        lines.append("| " + " | ".join([str(r["seed"])] + cells(value) + tail) + " |")
    mean = lambda s: f"**{s['mean']:.1f} ± {s['std']:.1f}**"
    tail = ([mean(summary["gap"])] if "gap" in summary else []) + [
        f"{summary['wall_s']['mean']:.0f}", f"{100 * summary['cpu_utilisation']['mean']:.0f}",
        f"{summary['peak_rss_mib']['max']:.0f} (max)"]
    lines.append("| mean ± sd | " + " | ".join(cells(lambda g, c: mean(summary[g][c])) + tail) + " |")
    for g in groups:
        s = summary[g]["miou"]
        seeds = f"{len(rows)} seed{'s' if len(rows) > 1 else ''}"
        lines.append(f"\n{g} mIoU over {seeds}: {s['mean']:.1f} ± {s['std']:.1f} "
                     f"(range {s['min']:.1f}–{s['max']:.1f})")
    return "\n".join(lines) + "\n"


def main() -> None:
    argv = sys.argv[1:]
    train_args = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--train", nargs="+", required=True, help="training recordings")
    p.add_argument("--val", nargs="+", required=True, help="held-out recordings (home)")
    p.add_argument("--cross", nargs="*", default=[], help="recordings of another city")
    p.add_argument("--seeds", nargs="+", type=int, default=[7, 8, 9])
    p.add_argument("--bin", default="target/release/trackletmapper")
    args = p.parse_args(argv)
    args.train_args = train_args
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [bench_seed(args, seed) for seed in args.seeds]
    summary = summarise(rows)
    report = markdown(rows, summary)
    config = {"train": args.train, "val": args.val, "cross": args.cross,
              "train_args": train_args, "seeds": args.seeds}
    (args.out / "bench.json").write_text(
        json.dumps({"config": config, "seeds": rows, "summary": summary}, indent=2))
    (args.out / "bench.md").write_text(
        f"`{' '.join(sys.argv)}`\n\n" + report)
    print(report, end="")


if __name__ == "__main__":
    main()
