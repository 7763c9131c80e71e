"""Runs the task graph on Ray.

Each task is a Ray task (:func:`execute`) that runs one ``trackletmapper`` command on
whichever node has its resources, after the tasks it depends on (their results are its
arguments, so Ray orders them). Completion is a marker ``fleet/tasks/ID.json`` holding the
task's key, written atomically after the command succeeds; the driver skips a task whose
marker holds its key. The stages write every file atomically, so a task killed with its
node leaves no partial file under a final name, and its retry on another node (Ray's
``max_retries``) writes the same bytes. Each attempt leaves ``fleet/attempts/ID.N.json``
(the node, the start), which the report counts as retries.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections import Counter
from pathlib import Path

import ray

from . import graph
from .manifest import Manifest

#: Retries of a task whose node or worker died (a failing command is not retried: it
#: would fail again).
MAX_RETRIES = 3


class TaskFailed(Exception):
    """A command exited non-zero; the message names the task, the command, its error."""


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{path.name}-{uuid.uuid4().hex[:8]}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _die_with_parent() -> None:
    """In the child: SIGKILL when the Ray worker that started it dies (with its node)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


@ray.remote(max_retries=MAX_RETRIES, retry_exceptions=False)
def execute(spec: dict, *upstream) -> dict:
    """Runs one task on this node (``spec``: :func:`_spec`); ``upstream`` only orders it."""
    node = ray.get_runtime_context().get_node_id()
    fleet = Path(spec["fleet"])
    started = time.time()
    attempt = fleet / "attempts" / f"{spec['marker'][:-5]}.{uuid.uuid4().hex[:8]}.json"
    write_atomic(attempt, json.dumps({"task": spec["id"], "node": node, "started": started}))
    binary = spec["binary"]
    found = shutil.which(binary) if os.sep not in binary else (binary if os.access(binary, os.X_OK) else None)
    if not found:
        raise TaskFailed(
            f"task {spec['id']}: the trackletmapper binary {binary!r} is not on node {node} "
            "(install the same build on every node, or give its path with --binary)"
        )
    argv = [found, *spec["argv"][1:]]
    log = fleet / "logs" / f"{spec['marker'][:-5]}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "wb") as f:
        env = {**spec["env"], **os.environ}  # the node's own settings first
        proc = subprocess.run(argv, stdout=f, stderr=subprocess.PIPE, preexec_fn=_die_with_parent, env=env)
        f.write(proc.stderr)
    if proc.returncode != 0:
        err = proc.stderr.decode(errors="replace").strip().splitlines()
        # The error, without the backtrace RUST_BACKTRACE may add.
        cut = next((i for i, l in enumerate(err) if l.strip().lower().startswith("stack backtrace")), len(err))
        err = err[:cut][:8]
        raise TaskFailed(
            f"task {spec['id']} failed (exit {proc.returncode}): {' '.join(argv)}\n  "
            + "\n  ".join(err or ["(no output)"])
        )
    wall = time.time() - started
    result = {"id": spec["id"], "key": spec["key"], "node": node, "wall_s": wall, "started": started}
    write_atomic(fleet / "tasks" / spec["marker"], json.dumps(result, indent=1))
    return result


def _spec(t: graph.Task, key: str, binary: str, fleet: Path) -> dict:
    return {
        "id": t.id,
        "argv": t.argv,
        "key": key,
        "binary": binary,
        "fleet": str(fleet),
        "marker": t.marker_name(),
        # The driver's ONNX Runtime library, for nodes that do not set their own.
        "env": {k: v for k, v in os.environ.items() if k == "ORT_DYLIB_PATH"},
    }


def done_marker(fleet: Path, t: graph.Task, key: str) -> dict | None:
    try:
        m = json.loads((fleet / "tasks" / t.marker_name()).read_text())
    except (OSError, ValueError):
        return None
    return m if m.get("key") == key else None


class Progress:
    """Tasks done / total per stage, and retries, on one line each time a task ends."""

    def __init__(self, tasks: list[graph.Task], fleet: Path, stream=sys.stderr, enabled=True):
        self.total = {s: 0 for s in graph.STAGES}
        for t in tasks:
            self.total[t.stage] += 1
        self.done = {s: 0 for s in graph.STAGES}
        self.skipped = 0
        self.failed = 0
        self.stream, self.enabled = stream, enabled
        self.attempts = fleet / "attempts"
        self.retries, self.counted_at = 0, 0.0

    def count_retries(self) -> int:
        """Attempts beyond the first per task (files of every run of the job; counted at
        most every 2 s, the directory can hold a file per task)."""
        if time.time() - self.counted_at > 2.0:
            per_task = Counter(p.name.rsplit(".", 2)[0] for p in self.attempts.glob("*.json"))
            self.retries = sum(n - 1 for n in per_task.values())
            self.counted_at = time.time()
        return self.retries

    def finish(self, t: graph.Task, skipped=False, failed=False):
        if failed:
            self.failed += 1
        else:
            self.done[t.stage] += 1
        self.skipped += skipped
        if self.enabled:
            parts = [f"{s} {self.done[s]}/{n}" for s, n in self.total.items() if n]
            extra = f" · {self.skipped} skipped (done before)" if self.skipped else ""
            extra += f" · {self.failed} failed" if self.failed else ""
            retries = self.count_retries()
            extra += f" · {retries} retried" if retries else ""
            print(f"[fleet] {' · '.join(parts)}{extra}", file=self.stream, flush=True)


def run(m: Manifest, out: Path, address: str | None, progress=True) -> dict:
    """Runs the job; returns the report (also written to ``out/fleet/report.{json,md}``).
    Raises :class:`TaskFailed` with every failed task's error after the others finish."""
    from . import report

    out = Path(out).resolve()
    fleet = out / "fleet"
    tasks = graph.build(m, out)
    digest = graph.binary_digest(m.binary)
    keys = graph.keys(tasks, digest)
    for sub in ("tasks", "attempts", "logs"):
        (fleet / sub).mkdir(parents=True, exist_ok=True)
    _remove_stale_temps(fleet)
    started = time.time()
    if address in (None, "local"):
        ray.init(include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    try:
        nodes = [n["NodeID"] for n in ray.nodes() if n.get("Alive")]
        bar = Progress(tasks, fleet, enabled=progress)
        refs: dict[str, object] = {}
        results: dict[str, dict] = {}
        pending: dict[object, graph.Task] = {}
        for t in tasks:
            prior = done_marker(fleet, t, keys[t.id])
            if prior is not None:
                results[t.id] = {**prior, "skipped": True}
                refs[t.id] = prior
                bar.finish(t, skipped=True)
                continue
            opts = {"num_cpus": t.cpus, "memory": t.memory_mib << 20, "name": t.id}
            if t.gpus:
                opts["num_gpus"] = t.gpus
            ref = execute.options(**opts).remote(_spec(t, keys[t.id], m.binary, fleet), *[refs[d] for d in t.deps])
            refs[t.id] = ref
            pending[ref] = t
        errors: list[str] = []
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            t = pending.pop(ready[0])
            try:
                results[t.id] = {**ray.get(ready[0]), "skipped": False}
                bar.finish(t)
            except Exception as e:  # noqa: BLE001 - Ray wraps the task's own error
                cause = e.cause if isinstance(e, ray.exceptions.RayTaskError) else e
                msg = str(cause).strip() or repr(cause)
                results[t.id] = {"id": t.id, "failed": msg}
                # A task that failed because an upstream one did is not a cause of its own.
                if not any(results.get(d, {}).get("failed") for d in t.deps):
                    errors.append(msg)
                bar.finish(t, failed=True)
        rep = report.build(tasks, results, fleet, time.time() - started, nodes)
        report.write(fleet, rep)
        if errors:
            raise TaskFailed("\n".join(errors))
        return rep
    finally:
        ray.shutdown()


def _remove_stale_temps(fleet: Path) -> None:
    """Temps of markers a killed driver or worker left behind."""
    for sub in ("tasks", "attempts"):
        for p in (fleet / sub).glob(".tmp-*"):
            p.unlink(missing_ok=True)
