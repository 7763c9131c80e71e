"""The task graph and the manifest, without a cluster: the training task's command, the
merge trees' shape, and manifest errors naming the entry and field."""

from __future__ import annotations

import tempfile
import unittest
from pathlib import Path

from trackletmapper_fleet import graph, manifest


def recording(root: Path, name: str) -> str:
    (root / name).mkdir(parents=True)
    (root / name / "calibration.toml").write_text("")
    return name


class Graph(unittest.TestCase):
    def setUp(self):
        self.dir = Path(tempfile.mkdtemp(prefix="fleet-graph-"))

    def load(self, text: str) -> manifest.Manifest:
        p = self.dir / "m.toml"
        p.write_text(text)
        return manifest.load(p)

    def test_training_is_one_task_and_the_maps_use_its_model(self):
        recs = "".join(
            f'[[recordings]]\npath = "{recording(self.dir, f"r{i}")}"\narea = "{"a" if i < 5 else "b"}"\n'
            f'split = "{"eval" if i == 6 else "train"}"\n'
            for i in range(7)
        )
        m = self.load('[train]\nepochs = 2\ncpus = 2\n[fleet]\nfan_in = 2\n' + recs)
        tasks = graph.build(m, self.dir / "out")
        by_id = {t.id: t for t in tasks}
        train = by_id["train"]
        self.assertEqual(train.cpus, 2)
        argv = train.argv
        self.assertEqual(argv[:2], [graph.BIN, "train"])
        self.assertIn("--resume", argv)
        val = argv.index("--val")
        self.assertEqual(argv[val + 1], str(self.dir / "r6"))
        self.assertEqual(sorted(train.deps), sorted(f"label:r{i}" for i in range(7)))
        model = str(self.dir / "out/models/d0.onnx")
        for i in range(7):
            t = by_id[f"map:r{i}"]
            self.assertIn("train", t.deps)
            self.assertEqual(t.argv[t.argv.index("--model") + 1], model)
        # Area a: 5 runs, fan-in 2 → 2 + 1 + 1 merges (a lone input goes up unmerged).
        self.assertEqual(sum(t.stage == "traffic" and t.area == "a" for t in tasks), 4)
        self.assertEqual(sum(t.stage == "mapmerge" and t.area == "b" for t in tasks), 1)
        root = by_id["traffic:a:L3-000"].argv
        self.assertTrue(root[root.index("--out") + 1].endswith("traffic/a/usage.txt"))
        # Topological order: every dependency comes first.
        seen = set()
        for t in tasks:
            self.assertTrue(set(t.deps) <= seen, t.id)
            seen.add(t.id)
        keys = graph.keys(tasks, "bin")
        self.assertEqual(len(set(keys.values())), len(tasks))
        self.assertEqual(keys, graph.keys(tasks, "bin"))
        self.assertNotEqual(keys["map:r0"], graph.keys(tasks, "other bin")["map:r0"])

    def test_manifest_errors_name_the_entry_and_field(self):
        r = recording(self.dir, "r0")
        cases = [
            ("", "recordings: expected one or more [[recordings]]"),
            ('[[recordings]]\npath = "nope"\narea = "a"\n', "recordings[0].path"),
            (f'[[recordings]]\npath = "{r}"\n', "recordings[0].area"),
            (f'[[recordings]]\npath = "{r}"\narea = "a"\nsplit = "test"\n', "recordings[0].split"),
            (f'[[recordings]]\npath = "{r}"\narea = "a"\n[[recordings]]\npath = "{r}"\narea = "a"\n', "listed twice"),
            (f'[fleet]\nfan_in = 1\n[[recordings]]\npath = "{r}"\narea = "a"\n', "fleet.fan_in"),
            (f'[fleet]\ncpus = "two"\n[[recordings]]\npath = "{r}"\narea = "a"\n', "fleet.cpus: expected int or float"),
            (f'[annotate]\nvariants = ["ego"]\n[[recordings]]\npath = "{r}"\narea = "a"\n', "annotate.variants"),
            (f'[map]\nmodel = "x.onnx"\n[[recordings]]\npath = "{r}"\narea = "a"\n', "map.model: no such file"),
            (f'colour = 1\n[[recordings]]\npath = "{r}"\narea = "a"\n', "colour: unknown key"),
            ("[[recordings]\n", "not TOML"),
            (f'binary = 3\n[[recordings]]\npath = "{r}"\narea = "a"\n', "m.toml: binary: expected str"),
        ]
        for text, want in cases:
            with self.assertRaises(manifest.ManifestError, msg=want) as e:
                self.load(text)
            self.assertIn(want, str(e.exception))
            self.assertIn("m.toml", str(e.exception))


if __name__ == "__main__":
    unittest.main()
