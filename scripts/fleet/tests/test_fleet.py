"""The fleet driver end to end on a local Ray cluster of three nodes on 127.0.0.1.

Six runs of one small synthetic area go through every stage but training (detect with
the test detector, annotate in two steps with the traffic map's merge tree, the per-run
maps and their merge tree, D1). Checked:

* the fleet's outputs (labels, usage grids, maps, mesh, D1) are byte-identical to
  running ``trackletmapper-fleet commands`` one after the other on this machine (JSON
  without its timings), and its tasks ran on more than one node;
* a worker node removed while one of its tasks runs: the task is retried elsewhere and
  the job's outputs are the same;
* the driver killed mid-job: the rerun skips every completed task and ends with the same
  outputs, no temp file left;
* bad input: a missing recording, two areas in one map, a binary missing on the nodes.

Ray only uses 127.0.0.1 inside a network namespace whose only interface is loopback:
``scripts/test.sh`` runs this file under ``unshare -n``; elsewhere it fails, never skips.
Environment: ``TRACKLETMAPPER_BIN`` (default ``target/debug/trackletmapper``).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import unittest
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
BIN = Path(os.environ.get("TRACKLETMAPPER_BIN", REPO / "target/debug/trackletmapper")).resolve()
DETECTOR = REPO / "host/tests/fixtures/detect/yolo_test.onnx"
RUNS = 6
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

import ray  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402


def tree(*roots: Path) -> dict[str, bytes]:
    """Every file under the roots (path → bytes), JSON without timings; skips the
    driver's own ``fleet/`` directory."""
    out = {}
    for root in roots:
        for p in sorted(root.rglob("*")):
            if not p.is_file() or "fleet" in p.relative_to(root).parts[:1]:
                continue
            data = p.read_bytes()
            if p.suffix == ".json":
                data = json.dumps(without_timings(json.loads(data)), sort_keys=True).encode()
            out[str(p)] = data
    return out


def without_timings(v):
    if isinstance(v, dict):
        return {
            k: without_timings(x)
            for k, x in v.items()
            if not (k in ("seconds", "timings_s") or k.startswith("seconds_") or k.endswith("_per_second"))
        }
    if isinstance(v, list):
        return [without_timings(x) for x in v]
    return v


def fleet(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "trackletmapper_fleet", *args], capture_output=True, text=True, **kw
    )


class Fleet(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        nets = sorted(name for _, name in socket.if_nameindex())
        if nets != ["lo"]:
            raise AssertionError(
                f"network interfaces {nets}: run under `unshare -n` with only loopback up "
                "(scripts/test.sh does), so Ray talks over 127.0.0.1 only"
            )
        if not BIN.is_file():
            raise AssertionError(f"{BIN}: build trackletmapper first (cargo build), or set TRACKLETMAPPER_BIN")
        T0 = time.time()
        cls.tmp = Path(tempfile.mkdtemp(prefix="fleet-test-"))
        world = (REPO / "worlds/small.toml").read_text()
        world = world[: world.index("[[runs]]")] + "".join(
            f'\n[[runs]]\nname = "run{i}"\nsplit = "train"\nseed = {i + 1}\ncamera_frames = 8\n'
            for i in range(RUNS)
        )
        (cls.tmp / "world.toml").write_text(world)
        subprocess.run(
            [BIN, "synth", "--world", cls.tmp / "world.toml", "--out", cls.tmp / "pristine", "--quiet"],
            check=True,
            capture_output=True,
        )
        # The job always runs at the same paths (they are in its outputs), from a fresh copy.
        cls.work = cls.tmp / "work"
        manifest = ['[fleet]\nfan_in = 2\n[annotate]\nvariants = ["d0", "ego"]\n']
        manifest.append(f'[detect]\nmodel = "{DETECTOR}"\nargs = ["--score", "0.6"]\n')
        for i in range(RUNS):
            manifest.append(f'[[recordings]]\npath = "data/run{i}"\narea = "small"\n')
        cls.manifest = cls.tmp / "manifest.toml"
        cls.manifest.write_text("".join(manifest))
        # A binary that takes half a second longer per command, so that tests can catch tasks
        # while they run.
        cls.slow = cls.tmp / "slow-trackletmapper"
        cls.slow.write_text(f'#!/bin/sh\nsleep 0.5\nexec "{BIN}" "$@"\n')
        cls.slow.chmod(0o755)

        # The reference: the same commands by hand, one after the other.
        cls.fresh()
        cmds = fleet("commands", str(cls.work / "manifest.toml"), "--out", str(cls.work / "out"), "--binary", str(BIN))
        assert cmds.returncode == 0, cmds.stderr
        for line in cmds.stdout.splitlines():
            subprocess.run(line, shell=True, check=True, capture_output=True)
        print(f"[test_fleet] synth + reference by hand: {time.time() - T0:.1f} s", file=sys.stderr)
        cls.reference = tree(cls.work / "data", cls.work / "out")
        assert any("annotation/d1/labels" in k for k in cls.reference), "the reference has no D1"

        cls.cluster = Cluster(
            initialize_head=True,
            head_node_args={"num_cpus": 1, "object_store_memory": 100 << 20},
        )
        cls.workers = [cls.cluster.add_node(num_cpus=1, object_store_memory=100 << 20) for _ in range(2)]
        cls.cluster.wait_for_nodes()
        print(f"[test_fleet] cluster of 3 nodes up: {time.time() - T0:.1f} s", file=sys.stderr)

    @classmethod
    def tearDownClass(cls):
        cluster = getattr(cls, "cluster", None)
        if cluster is not None:
            cluster.shutdown()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    @classmethod
    def fresh(cls):
        shutil.rmtree(cls.work, ignore_errors=True)
        shutil.copytree(cls.tmp / "pristine", cls.work / "data")
        shutil.copy(cls.manifest, cls.work / "manifest.toml")

    def run_fleet(self, binary=BIN, manifest=None, **kw):
        return fleet(
            "run",
            str(manifest or self.work / "manifest.toml"),
            "--out",
            str(self.work / "out"),
            "--address",
            self.cluster.address,
            "--binary",
            str(binary),
            **kw,
        )

    def start_fleet(self, binary):
        return subprocess.Popen(
            [sys.executable, "-m", "trackletmapper_fleet", "run", str(self.work / "manifest.toml"),
             "--out", str(self.work / "out"), "--address", self.cluster.address, "--binary", str(binary),
             "--quiet"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    def assert_reference(self):
        got = tree(self.work / "data", self.work / "out")
        self.assertEqual(sorted(got), sorted(self.reference))
        differ = [k for k in got if got[k] != self.reference[k]]
        self.assertEqual(differ, [], "differ from the commands run by hand")
        temps = [p for p in self.work.rglob(".tmp-*")]
        self.assertEqual(temps, [], "temp files left")

    def setUp(self):
        self.t0 = time.time()

    def tearDown(self):
        print(f"[test_fleet] {self.id().rsplit('.', 1)[-1]}: {time.time() - self.t0:.1f} s", file=sys.stderr)

    def report(self):
        return json.loads((self.work / "out/fleet/report.json").read_text())

    def test_1_outputs_equal_the_commands_by_hand(self):
        self.fresh()
        r = self.run_fleet()
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("[fleet] detect 6/6 · shard 6/6 · traffic 5/5", r.stderr)
        self.assert_reference()
        rep = self.report()
        nodes = {t["node"] for t in rep["tasks"]}
        self.assertGreaterEqual(len(nodes), 2, "every task ran on one node")
        self.assertEqual(rep["stages"]["traffic"]["tasks"], 5)  # 6 shards, fan-in 2
        self.assertTrue((self.work / "out/fleet/report.md").is_file())
        # A rerun has nothing to do.
        r = self.run_fleet()
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("0 tasks ran", r.stdout)

    def test_2_a_worker_node_dies_mid_task(self):
        self.fresh()
        proc = self.start_fleet(self.slow)
        worker_ids = {n.node_id: n for n in self.workers}
        victim = None
        deadline = time.time() + 120
        while victim is None and time.time() < deadline and proc.poll() is None:
            for p in (self.work / "out/fleet/attempts").glob("*.json"):
                try:
                    a = json.loads(p.read_text())
                except (OSError, ValueError):
                    continue
                if a["node"] in worker_ids and time.time() - a["started"] < 0.25:
                    victim = worker_ids[a["node"]], a["task"]
                    break
            time.sleep(0.02)
        self.assertIsNotNone(victim, "no task seen running on a worker node")
        self.cluster.remove_node(victim[0])
        self.workers.remove(victim[0])
        out, err = proc.communicate(timeout=300)
        self.workers.append(self.cluster.add_node(num_cpus=1, object_store_memory=100 << 20))
        self.assertEqual(proc.returncode, 0, err)
        self.assert_reference()
        rows = {t["id"]: t for t in self.report()["tasks"]}
        self.assertGreaterEqual(rows[victim[1]]["attempts"], 2, f"{victim[1]} was not retried")
        self.assertNotEqual(rows[victim[1]]["node"], victim[0].node_id)

    def test_3_the_driver_dies_and_the_rerun_resumes(self):
        self.fresh()
        proc = self.start_fleet(self.slow)
        markers = self.work / "out/fleet/tasks"
        deadline = time.time() + 120
        while time.time() < deadline and len(list(markers.glob("*.json"))) < 8:
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done = len(list(markers.glob("*.json")))
        self.assertGreaterEqual(done, 8)
        self.assertFalse((self.work / "out/maps/small/mesh.ply").exists(), "the job had finished")
        r = self.run_fleet(binary=self.slow)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assert_reference()
        skipped = sum(t["skipped"] for t in self.report()["tasks"])
        self.assertGreaterEqual(skipped, done)

    def test_4_bad_input(self):
        # A missing recording: named with its manifest entry; nothing runs.
        self.fresh()
        bad = self.work / "missing.toml"
        bad.write_text((self.work / "manifest.toml").read_text() + '[[recordings]]\npath = "data/nope"\narea = "small"\n')
        r = self.run_fleet(manifest=bad)
        self.assertEqual(r.returncode, 2)
        self.assertIn("recordings[6].path", r.stderr)
        self.assertIn("data/nope does not exist", r.stderr)
        self.assertFalse((self.work / "out").exists())

        # Two areas in one map: a run of another area (its poses 2 km away) listed as
        # one of "small". The merge of the traffic map names it; the shards and labels
        # already written stay.
        poses = self.work / "data/run5/poses.txt"
        lines = []
        for line in poses.read_text().splitlines():
            f = line.split()
            if line.startswith("#") or len(f) < 3:
                lines.append(line)
                continue
            f[1] = repr(float(f[1]) + 2000.0)
            lines.append(" ".join(f))
        poses.write_text("\n".join(lines) + "\n")
        r = self.run_fleet()
        self.assertEqual(r.returncode, 1)
        self.assertIn("run5", r.stderr)
        self.assertIn("different areas", r.stderr)
        shard = self.work / "data/run0/annotation/traffic/shard.txt"
        self.assertTrue(shard.is_file())
        self.assertTrue((self.work / "out/fleet/tasks/shard--run0.json").is_file())
        self.assertIn("## Failed", (self.work / "out/fleet/report.md").read_text())

        # A binary missing on the nodes.
        self.fresh()
        r = self.run_fleet(binary="/nonexistent/trackletmapper")
        self.assertEqual(r.returncode, 1)
        self.assertIn("'/nonexistent/trackletmapper' is not on node", r.stderr)


if __name__ == "__main__":
    unittest.main()
