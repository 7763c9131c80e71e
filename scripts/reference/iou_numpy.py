"""Fixture for host/tests/eval_reference.rs: image IoU from a NumPy confusion matrix.

Writes random train-id label PNGs (ground truth and prediction, values in {0,1,2,3,255},
with regions so classes co-occur) and the reference confusion matrix, per-class IoU and
mIoU computed the Cityscapes way with NumPy: ground truth 255 ignored, a prediction of 255
counts as a miss of the true class, IoU_k = TP / (TP + FP + FN) over all frames, mIoU over
the classes present in the ground truth or the prediction.

    python scripts/reference/iou_numpy.py host/tests/fixtures/eval
"""
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

K = 4


def main(out: Path) -> None:
    rng = np.random.default_rng(12)
    (out / "gt").mkdir(parents=True, exist_ok=True)
    (out / "pred").mkdir(parents=True, exist_ok=True)
    total = np.zeros((K, K + 1), dtype=np.int64)
    for i in range(3):
        h, w = 30, 40
        gt = np.zeros((h, w), np.uint8)
        gt[:, :10] = 0
        gt[:, 10:22] = 1
        gt[:, 22:34] = 2
        gt[:, 34:] = 3
        gt[rng.random((h, w)) < 0.08] = 255
        pred = gt.copy()
        flip = rng.random((h, w)) < 0.3
        pred[flip] = rng.choice([0, 1, 2, 3, 255], size=flip.sum())
        if i == 2:
            pred[:, 34:] = 1  # a class never predicted in one frame
        Image.fromarray(gt).save(out / "gt" / f"{i:06d}.png")
        Image.fromarray(pred).save(out / "pred" / f"{i:06d}.png")
        g = gt.reshape(-1).astype(np.int64)
        p = pred.reshape(-1).astype(np.int64)
        keep = g < K
        g, p = g[keep], p[keep]
        p = np.where(p < K, p, K)  # column K = "none"
        total += np.bincount(g * (K + 1) + p, minlength=K * (K + 1)).reshape(K, K + 1)
    tp = np.diag(total[:, :K])
    fp = total[:, :K].sum(axis=0) - tp
    fn = total.sum(axis=1) - tp
    union = tp + fp + fn
    iou = [float(t / u) if u > 0 else None for t, u in zip(tp, union)]
    defined = [v for v in iou if v is not None]
    ref = {
        "frames": 3,
        "counts": total[:, :K].tolist(),
        "missed": total[:, K].tolist(),
        "iou": iou,
        "miou": sum(defined) / len(defined),
        "accuracy": float(tp.sum() / total.sum()),
    }
    (out / "reference.json").write_text(json.dumps(ref, indent=1) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
