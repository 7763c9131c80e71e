"""The job manifest: which recordings, of which areas, through which stages.

A TOML file (the format is in ``scripts/fleet/README.md``). Relative paths are relative
to the manifest's directory; every path must name the same file on every node (a shared
filesystem). Errors name the manifest, the entry and the field, and what was expected.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

SPLITS = ("train", "eval")
VARIANTS = ("d0", "ego")


class ManifestError(Exception):
    """A manifest that cannot be run; the message names the file and the field."""


@dataclasses.dataclass(frozen=True)
class Recording:
    path: Path
    area: str
    split: str
    #: Unique among the manifest's recordings: names per-run outputs and tasks.
    name: str


@dataclasses.dataclass(frozen=True)
class Train:
    labels: str
    epochs: int
    max_steps: int
    cpus: float
    gpus: float
    memory_mib: int
    args: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class Manifest:
    path: Path
    binary: str
    recordings: tuple[Recording, ...]
    #: The detector ONNX model; ``None``: the recordings' own ``detections/det.txt``.
    detector: Path | None
    detect_args: tuple[str, ...]
    annotate_config: Path | None
    variants: tuple[str, ...]
    #: Training of the map's model; ``None``: the map fuses ``map_labels`` (or ``map_model``).
    train: Train | None
    map_model: Path | None
    map_labels: str | None
    map_config: Path | None
    reproject_args: tuple[str, ...]
    #: Inputs per merge task of the reduction trees.
    fan_in: int
    cpus: float
    memory_mib: int
    detect_gpus: float

    def areas(self) -> dict[str, list[Recording]]:
        """Recordings per area, in manifest order."""
        out: dict[str, list[Recording]] = {}
        for r in self.recordings:
            out.setdefault(r.area, []).append(r)
        return out


def load(path: Path, binary: str | None = None) -> Manifest:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ManifestError(f"{path}: cannot read the manifest: {e.strerror}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ManifestError(f"{path}: not TOML: {e}") from None
    return parse(path, doc, binary)


def parse(path: Path, doc: dict, binary: str | None = None) -> Manifest:
    base = path.parent.resolve()

    def fail(where: str, why: str) -> ManifestError:
        return ManifestError(f"{path}: {where}: {why}")

    def table(name: str) -> dict:
        t = doc.get(name, {})
        if not isinstance(t, dict):
            raise fail(name, "expected a table")
        return t

    def typed(t: dict, where: str, key: str, kind, default):
        v = t.get(key, default)
        if v is None:
            return v
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if (isinstance(v, bool) and bool not in kinds) or not isinstance(v, kinds):
            names = " or ".join(k.__name__ for k in kinds)
            raise fail(f"{where}.{key}" if where else key, f"expected {names}, found {v!r}")
        return v

    def file(t: dict, where: str, key: str) -> Path | None:
        v = typed(t, where, key, str, None)
        if v is None:
            return None
        p = (base / v).resolve()
        if not p.is_file():
            raise fail(f"{where}.{key}", f"no such file: {p}")
        return p

    def args(t: dict, where: str) -> tuple[str, ...]:
        v = t.get("args", [])
        if not isinstance(v, list) or not all(isinstance(a, str) for a in v):
            raise fail(f"{where}.args", f"expected a list of strings, found {v!r}")
        return tuple(v)

    known = {"binary", "recordings", "detect", "annotate", "train", "map", "reproject", "fleet"}
    for k in doc:
        if k not in known:
            raise fail(k, f"unknown key (expected one of {', '.join(sorted(known))})")

    recs = doc.get("recordings")
    if not isinstance(recs, list) or not recs:
        raise fail("recordings", "expected one or more [[recordings]] tables")
    recordings: list[Recording] = []
    names: dict[str, int] = {}
    seen: dict[Path, int] = {}
    for i, r in enumerate(recs):
        where = f"recordings[{i}]"
        if not isinstance(r, dict):
            raise fail(where, "expected a table")
        for k in r:
            if k not in ("path", "area", "split"):
                raise fail(f"{where}.{k}", "unknown key (expected path, area, split)")
        p = typed(r, where, "path", str, None)
        if p is None:
            raise fail(f"{where}.path", "missing: the recording's directory")
        rec = (base / p).resolve()
        if not (rec / "calibration.toml").is_file():
            what = "does not exist" if not rec.exists() else "is not a recording (no calibration.toml)"
            raise fail(f"{where}.path", f"{rec} {what}")
        if rec in seen:
            raise fail(f"{where}.path", f"{rec} is listed twice (also recordings[{seen[rec]}])")
        seen[rec] = i
        area = typed(r, where, "area", str, None)
        if not area or "/" in area or area.startswith("."):
            raise fail(f"{where}.area", f"expected the name of the recording's area, found {area!r}")
        split = typed(r, where, "split", str, "train")
        if split not in SPLITS:
            raise fail(f"{where}.split", f"expected one of {', '.join(SPLITS)}, found {split!r}")
        name = rec.name
        if name in names:
            names[name] += 1
            name = f"{name}-{names[name]}"
        names.setdefault(name, 0)
        recordings.append(Recording(rec, area, split, name))

    detect = table("detect")
    annotate = table("annotate")
    variants = annotate.get("variants", ["d0"])
    if not isinstance(variants, list) or any(v not in VARIANTS for v in variants) or "d0" not in variants:
        raise fail(
            "annotate.variants",
            f"expected a list of {', '.join(VARIANTS)} with d0 (the map and D1 read it), found {variants!r}",
        )
    train_t = doc.get("train")
    train = None
    if train_t is not None:
        if not isinstance(train_t, dict):
            raise fail("train", "expected a table")
        if not any(r.split == "train" for r in recordings):
            raise fail("train", 'no recording has split = "train" to train on')
        train = Train(
            labels=typed(train_t, "train", "labels", str, "annotation/d0"),
            epochs=typed(train_t, "train", "epochs", int, 20),
            max_steps=typed(train_t, "train", "max_steps", int, 0),
            cpus=float(typed(train_t, "train", "cpus", (int, float), 1)),
            gpus=float(typed(train_t, "train", "gpus", (int, float), 0)),
            memory_mib=typed(train_t, "train", "memory_mib", int, 4096),
            args=args(train_t, "train"),
        )
    map_t = table("map")
    map_model = file(map_t, "map", "model")
    map_labels = typed(map_t, "map", "labels", str, None)
    if train is None and map_model is None and map_labels is None:
        map_labels = "annotation/d0"
    if train is not None and map_model is not None:
        raise fail("map.model", "a [train] table trains the map's model: give one or the other")
    fleet = table("fleet")
    fan_in = typed(fleet, "fleet", "fan_in", int, 4)
    if fan_in < 2:
        raise fail("fleet.fan_in", f"expected at least 2 inputs per merge, found {fan_in}")
    bin_ = binary or typed(doc, "", "binary", str, "trackletmapper")
    if "/" in bin_ and not Path(bin_).is_absolute():
        bin_ = str((base / bin_).resolve())
    return Manifest(
        path=path,
        binary=bin_,
        recordings=tuple(recordings),
        detector=file(detect, "detect", "model"),
        detect_args=args(detect, "detect"),
        annotate_config=file(annotate, "annotate", "config"),
        variants=tuple(dict.fromkeys(variants)),
        train=train,
        map_model=map_model,
        map_labels=map_labels,
        map_config=file(map_t, "map", "config"),
        reproject_args=args(table("reproject"), "reproject"),
        fan_in=fan_in,
        cpus=float(typed(fleet, "fleet", "cpus", (int, float), 1)),
        memory_mib=typed(fleet, "fleet", "memory_mib", int, 1024),
        detect_gpus=float(typed(detect, "detect", "gpus", (int, float), 0)),
    )
