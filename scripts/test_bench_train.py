"""Tests of scripts/bench_train.py (run by scripts/test.sh): the pooling and statistics, and the
whole flow against a stand-in `trackletmapper` that writes what `train` and `eval` write."""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import unittest
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import bench_train  # noqa: E402

# A stand-in binary: `train` writes the model and sidecar, `eval` a confusion matrix whose
# diagonal depends on the seed (in the model's name) and the recording, and logs each call.
FAKE_BIN = textwrap.dedent(
    """\
    #!/usr/bin/env python3
    import json, os, sys
    from pathlib import Path
    args = sys.argv[1:]
    with open(os.environ["FAKE_LOG"], "a") as log:
        log.write(" ".join(args) + "\\n")
    def value(flag):
        return args[args.index(flag) + 1]
    if args[0] == "train":
        out = Path(value("--out"))
        out.write_text("onnx")
        out.with_suffix(".json").write_text("{}")
    elif args[0] == "eval":
        seed = int(Path(value("--model")).stem.split("-")[1])
        hit = 90 - seed if args[1].endswith("a") else 50
        counts = [[hit if i == j else (100 - hit) // 3 for j in range(4)] for i in range(4)]
        out = Path(value("--out"))
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.json").write_text(json.dumps(
            {"images": {value("--model"): {"confusion": {"counts": counts, "missed": 0}}}}))
    """
)


class PoolingTest(unittest.TestCase):
    def test_pooled_iou_sums_the_matrices_before_dividing(self):
        a = [[8, 2, 0, 0], [0, 0, 0, 0], [0, 0, 5, 0], [0, 0, 0, 1]]
        b = [[0, 0, 0, 0], [1, 9, 0, 0], [0, 0, 5, 0], [0, 0, 0, 0]]
        iou = bench_train.pooled_iou([a, b])
        # obstacle: tp 8, truth 10, predicted 9 -> 8 / 11; road: 9 / (10 + 11 - 9)
        self.assertAlmostEqual(iou[0], 100 * 8 / 11)
        self.assertAlmostEqual(iou[1], 100 * 9 / 12)
        self.assertAlmostEqual(iou[2], 100.0)
        self.assertAlmostEqual(iou[3], 100.0)

    def test_spread_is_the_sample_standard_deviation(self):
        s = bench_train.spread([68.3, 72.8, 62.2])
        self.assertAlmostEqual(s["mean"], statistics.fmean([68.3, 72.8, 62.2]))
        self.assertAlmostEqual(s["std"], statistics.stdev([68.3, 72.8, 62.2]))
        self.assertEqual((s["min"], s["max"]), (62.2, 72.8))
        self.assertEqual(bench_train.spread([5.0])["std"], 0.0)


class FlowTest(unittest.TestCase):
    def test_trains_each_seed_once_and_reports_home_and_cross(self):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            fake = tmp / "trackletmapper"
            fake.write_text(FAKE_BIN)
            fake.chmod(0o755)
            log = tmp / "calls.txt"
            env = {**os.environ, "FAKE_LOG": str(log)}
            cmd = [sys.executable, str(Path(__file__).parent / "bench_train.py"),
                   "--out", str(tmp / "bench"), "--bin", str(fake), "--train", "r/t1", "r/t2",
                   "--val", "r/va", "--cross", "other/xb", "--seeds", "7", "8", "--",
                   "--epochs", "3"]
            first = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
            calls = log.read_text().splitlines()
            trains = [c for c in calls if c.startswith("train")]
            self.assertEqual(len(trains), 2)
            self.assertIn("--seed 7", trains[0])
            self.assertTrue(trains[0].endswith("--quiet --epochs 3"), trains[0])
            self.assertEqual(len([c for c in calls if c.startswith("eval")]), 4)

            bench = json.loads((tmp / "bench" / "bench.json").read_text())
            home = [row["home"]["miou"] for row in bench["seeds"]]
            # seed 7: diagonal 83, off-diagonal 5 -> 83 / (83 + 15 + 15)
            self.assertAlmostEqual(home[0], 100 * 83 / 113)
            self.assertAlmostEqual(bench["summary"]["home"]["miou"]["mean"], statistics.fmean(home))
            self.assertAlmostEqual(bench["seeds"][0]["gap"], home[0] - 100 * 50 / 146)  # 50 / (50 + 48 + 48)
            self.assertIn("home mIoU over 2 seeds", first.stdout)

            # A rerun retrains and re-evaluates nothing, and reports the same figures.
            log.write_text("")
            again = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
            self.assertEqual(log.read_text(), "")
            self.assertEqual(again.stdout, first.stdout)


if __name__ == "__main__":
    unittest.main()
