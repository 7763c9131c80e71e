"""The job as a graph of tasks, each one ``trackletmapper`` command.

Per area, in the order of the pipeline (``docs/ARCHITECTURE.md``, "Many recordings"):

* ``detect:R`` (with a ``[detect]`` model) and ``shard:R`` — ``annotate --shard-only``:
  tracks, ground, 3D tracklets and the run's usage shard, per recording;
* ``traffic:A:…`` — ``merge-traffic``, a tree of merges of the area's shards into
  ``traffic/A/usage.txt``;
* ``label:R`` — ``annotate --area-usage``: the run's D0 (and ego) labels;
* ``train`` — one task over every area's training runs (with a ``[train]`` table);
* ``map:R`` — the run's own map, and ``mapmerge:A:…`` — ``merge-maps``, a tree of merges
  into ``maps/A``;
* ``reproject:R`` — D1, the area's mesh rendered into the run's frames.

The trees are shaped by the manifest's order and ``fleet.fan_in`` only, never by which
task finishes first, and both merges are associative and commutative: the outputs are
those of running :func:`commands` one after the other on one machine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

from .manifest import Manifest, Recording

#: Placeholder for the binary in a task's argv: each node resolves its own.
BIN = "trackletmapper"


@dataclasses.dataclass
class Task:
    id: str
    stage: str
    argv: list[str]
    deps: list[str]
    cpus: float
    memory_mib: int
    gpus: float = 0.0
    #: Inputs from outside the graph whose change reruns the task: recordings (their
    #: sensor files) and files (models, configurations).
    fingerprints: list[Path] = dataclasses.field(default_factory=list)
    area: str | None = None

    def marker_name(self) -> str:
        return self.id.replace(":", "--").replace("/", "_") + ".json"


#: Stages in pipeline order (for progress and the report).
STAGES = ("detect", "shard", "traffic", "label", "train", "map", "mapmerge", "reproject")


def build(m: Manifest, out: Path) -> list[Task]:
    """The tasks of manifest ``m`` writing under ``out``, in a topological order."""
    out = Path(out).resolve()
    tasks: list[Task] = []
    threads = lambda cpus: ["--threads", str(max(1, int(cpus)))]  # noqa: E731
    quiet = ["--quiet"]
    ann_cfg = ["--config", str(m.annotate_config)] if m.annotate_config else []
    map_cfg = ["--config", str(m.map_config)] if m.map_config else []
    variants = ["--variant", ",".join(m.variants)]

    def task(id_, stage, argv, deps, cpus=m.cpus, gpus=0.0, memory=m.memory_mib, fps=(), area=None):
        t = Task(id_, stage, [BIN, *argv, *quiet], list(deps), cpus, memory, gpus, list(fps), area)
        tasks.append(t)
        return t

    def tree(stage, area, inputs, root, inner, argv_of, fps):
        """Merge tasks of ``fleet.fan_in`` inputs reducing ``inputs`` ((task id or None,
        path)) into ``root``; ``inner(level, j)`` names an inner merge's output. Returns
        the root task's id."""
        level = 1
        while True:
            groups = [inputs[i : i + m.fan_in] for i in range(0, len(inputs), m.fan_in)]
            last = len(groups) == 1
            nxt = []
            for j, g in enumerate(groups):
                if len(g) == 1 and not last:
                    nxt.extend(g)  # a lone input goes up a level unmerged
                    continue
                dest = root if last else inner(level, j)
                t = task(
                    f"{stage}:{area}:L{level}-{j:03}",
                    stage,
                    argv_of(dest, [p for _, p in g]),
                    [d for d, _ in g if d],
                    area=area,
                    fps=fps,
                )
                nxt.append((t.id, str(dest)))
            if last:
                return nxt[0][0]
            inputs, level = nxt, level + 1

    ann_fps = [m.annotate_config] if m.annotate_config else []
    map_fps = [m.map_config] if m.map_config else []
    areas = m.areas()
    labels: dict[str, str] = {}
    for area, recs in areas.items():
        shards = []
        for r in recs:
            deps = []
            # The recording's sensors, and its detections unless the job makes them.
            fps: list[Path] = [r.path, r.path / "detections" / "det.txt"]
            if m.detector:
                d = task(
                    f"detect:{r.name}",
                    "detect",
                    ["detect", "--model", str(m.detector), *m.detect_args, str(r.path), *threads(m.cpus)],
                    [],
                    gpus=m.detect_gpus,
                    fps=[r.path, m.detector],
                    area=area,
                )
                deps, fps = [d.id], []
            s = task(
                f"shard:{r.name}",
                "shard",
                ["annotate", "--shard-only", str(r.path), *variants, *ann_cfg, *threads(m.cpus)],
                deps,
                fps=fps + ann_fps,
                area=area,
            )
            shards.append((s.id, str(r.path / "annotation" / "traffic" / "shard.txt")))
        usage = out / "traffic" / area / "usage.txt"
        root = tree(
            "traffic",
            area,
            shards,
            usage,
            lambda level, j: out / "traffic" / f"{area}.parts" / f"L{level}-{j:03}.txt",
            lambda dest, ins: ["merge-traffic", *ins, "--out", str(dest), *ann_cfg],
            ann_fps,
        )
        for r in recs:
            t = task(
                f"label:{r.name}",
                "label",
                ["annotate", "--area-usage", str(usage), str(r.path), *variants, *ann_cfg, *threads(m.cpus)],
                [root, f"shard:{r.name}"],
                area=area,
            )
            labels[r.name] = t.id

    model: list[str] = []
    model_deps: list[str] = []
    if m.train:
        tr = m.train
        train_recs = [str(r.path) for r in m.recordings if r.split == "train"]
        val = [str(r.path) for r in m.recordings if r.split == "eval"]
        path = out / "models" / "d0.onnx"
        t = task(
            "train",
            "train",
            [
                "train",
                *train_recs,
                *(["--val", *val] if val else []),
                "--labels",
                tr.labels,
                "--epochs",
                str(tr.epochs),
                "--max-steps",
                str(tr.max_steps),
                *tr.args,
                "--out",
                str(path),
                "--resume",
                *threads(tr.cpus),
            ],
            [labels[r.name] for r in m.recordings],
            cpus=tr.cpus,
            gpus=tr.gpus,
            memory=tr.memory_mib,
        )
        model, model_deps = ["--model", str(path)], [t.id]
    elif m.map_model:
        model = ["--model", str(m.map_model)]
    if m.map_labels:
        model += ["--labels", m.map_labels]

    for area, recs in areas.items():
        runs = []
        for r in recs:
            dest = out / "maps" / f"{area}.parts" / "runs" / r.name
            t = task(
                f"map:{r.name}",
                "map",
                ["map", str(r.path), "--out", str(dest), *model, *map_cfg, *threads(m.cpus)],
                [labels[r.name], *model_deps],
                fps=([m.map_model] if m.map_model else []) + map_fps,
                area=area,
            )
            runs.append((t.id, str(dest)))
        final = out / "maps" / area
        root = tree(
            "mapmerge",
            area,
            runs,
            final,
            lambda level, j: out / "maps" / f"{area}.parts" / "tree" / f"L{level}-{j:03}",
            lambda dest, ins: ["merge-maps", *ins, "--out", str(dest), *map_cfg],
            map_fps,
        )
        for r in recs:
            task(
                f"reproject:{r.name}",
                "reproject",
                ["reproject", "--map", str(final), str(r.path), *m.reproject_args, *threads(m.cpus)],
                [root, labels[r.name]],
                area=area,
            )
    return tasks


def commands(tasks: list[Task], binary: str) -> list[list[str]]:
    """The tasks' commands in a topological order: the job by hand on one machine."""
    return [[binary, *t.argv[1:]] for t in tasks]


def fingerprint(path: Path) -> str:
    """A recording: its sensor files' names, sizes and modification times (a rerun after
    new data reruns its tasks; hashing every image of a fleet would cost a pass over the
    data; ``detections/`` is fingerprinted as a file where the job does not write it). A
    file: its contents' SHA-256."""
    h = hashlib.sha256()
    path = Path(path)
    if path.is_file():
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    if not path.exists():
        return "missing"
    sensors = ["calibration.toml", "meta.toml", "poses.txt", "camera", "lidar"]
    for top in sensors:
        p = path / top
        files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else []
        for f in files:
            st = f.stat()
            h.update(f"{f.relative_to(path)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def keys(tasks: list[Task], binary_digest: str) -> dict[str, str]:
    """Each task's key: its command, the binary, its outside inputs and its upstream keys."""
    out: dict[str, str] = {}
    prints: dict[Path, str] = {}
    for t in tasks:
        fps = []
        for p in t.fingerprints:
            if p not in prints:
                prints[p] = fingerprint(p)
            fps.append(prints[p])
        doc = {"argv": t.argv, "binary": binary_digest, "inputs": fps, "deps": [out[d] for d in t.deps]}
        out[t.id] = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
    return out


def binary_digest(binary: str) -> str:
    """The driver's copy of the binary (nodes must run the same build)."""
    import shutil

    found = shutil.which(binary) if os.sep not in binary else binary
    if found and Path(found).is_file():
        return fingerprint(Path(found))
    return f"unresolved:{binary}"
