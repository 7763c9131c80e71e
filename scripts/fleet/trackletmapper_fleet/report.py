"""The job report: ``fleet/report.json`` (every task: stage, node, wall time, attempts)
and ``fleet/report.md`` (a summary per stage)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from . import graph
from .runner import write_atomic


def build(tasks: list[graph.Task], results: dict, fleet: Path, wall_s: float, nodes: list[str]) -> dict:
    attempts = Counter()
    for p in (fleet / "attempts").glob("*.json"):
        try:
            attempts[json.loads(p.read_text())["task"]] += 1
        except (OSError, ValueError, KeyError):
            continue
    rows = []
    for t in tasks:
        r = results.get(t.id, {})
        rows.append(
            {
                "id": t.id,
                "stage": t.stage,
                "area": t.area,
                "node": r.get("node"),
                "wall_s": r.get("wall_s"),
                # Every attempt of every run of the job; retries are those beyond the first.
                "attempts": attempts[t.id],
                "skipped": bool(r.get("skipped")),
                "failed": r.get("failed"),
                "command": t.argv,
            }
        )
    stages = {}
    for s in graph.STAGES:
        mine = [r for r in rows if r["stage"] == s]
        if not mine:
            continue
        ran = [r for r in mine if not r["skipped"] and not r["failed"]]
        stages[s] = {
            "tasks": len(mine),
            "ran": len(ran),
            "skipped": sum(r["skipped"] for r in mine),
            "failed": sum(bool(r["failed"]) for r in mine),
            "retries": sum(max(0, r["attempts"] - 1) for r in mine if not r["skipped"]),
            "task_s": sum(r["wall_s"] or 0 for r in ran),
        }
    return {"wall_s": wall_s, "nodes": nodes, "stages": stages, "tasks": rows}


def write(fleet: Path, rep: dict) -> None:
    write_atomic(fleet / "report.json", json.dumps(rep, indent=1))
    lines = [
        "# Fleet job",
        "",
        f"{len(rep['tasks'])} tasks on {len(rep['nodes'])} nodes in {rep['wall_s']:.1f} s.",
        "",
        "| stage | tasks | ran | skipped | failed | retries | task-seconds |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for s, v in rep["stages"].items():
        lines.append(
            f"| {s} | {v['tasks']} | {v['ran']} | {v['skipped']} | {v['failed']} | {v['retries']} | {v['task_s']:.1f} |"
        )
    failed = [r for r in rep["tasks"] if r["failed"]]
    if failed:
        lines += ["", "## Failed", ""] + [f"- `{r['id']}`: {r['failed'].splitlines()[0]}" for r in failed]
    write_atomic(fleet / "report.md", "\n".join(lines) + "\n")
