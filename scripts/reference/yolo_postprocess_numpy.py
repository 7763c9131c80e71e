#!/usr/bin/env python3
"""NumPy reference of the YOLOv8 post-processing that host/src/detect implements (issue 15),
and the generator of the detector fixtures in host/tests/fixtures/detect/.

Pipeline (as Ultralytics `LetterBox` + `non_max_suppression` + `scale_boxes`, with the
class-wise NMS done per *mapped* class so that a car and a truck box on one object do not
both survive as "vehicle"):
  1. letterbox: r = min(H/h, W/w), resize to (round(w·r), round(h·r)) with cv2 INTER_LINEAR,
     pad with 114: left = round(dw/2 − 0.1), top = round(dh/2 − 0.1); RGB / 255, NCHW.
  2. decode: output (4 + C) × A; per anchor the best class (first on ties) and its score;
     keep score > score_threshold and best class in the class map.
  3. NMS: sort by score (descending, stable: ties keep anchor order); greedily keep a box
     unless a kept box of the same mapped class overlaps it with IoU > iou_threshold
     (IoU of x1y1x2y2 boxes in letterbox pixels, float64); at most max_det boxes.
  4. back to the image: (x − left)/r, (y − top)/r, clipped to [0, w] × [0, h].

Run (writes the fixtures, needs the test model from make_yolo_test_model.py):
  .venv/bin/python scripts/reference/yolo_postprocess_numpy.py
"""
import json
import pathlib

import cv2
import numpy as np

FIXTURES = pathlib.Path("host/tests/fixtures/detect")
COCO_TO_MOT = {0: 1, 2: 3, 3: 3, 5: 3, 7: 3}  # person → pedestrian; car, motorcycle, bus, truck → vehicle


def letterbox(rgb: np.ndarray, size=(640, 640)):
    h, w = rgb.shape[:2]
    new_h, new_w = size
    r = min(new_h / h, new_w / w)
    unpad_w, unpad_h = int(round(w * r)), int(round(h * r))
    dw, dh = (new_w - unpad_w) / 2, (new_h - unpad_h) / 2
    if (w, h) != (unpad_w, unpad_h):
        rgb = cv2.resize(rgb, (unpad_w, unpad_h), interpolation=cv2.INTER_LINEAR)
    top, bottom = int(round(dh - 0.1)), int(round(dh + 0.1))
    left, right = int(round(dw - 0.1)), int(round(dw + 0.1))
    out = cv2.copyMakeBorder(rgb, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(114, 114, 114))
    return out, r, left, top


def to_tensor(letterboxed: np.ndarray) -> np.ndarray:
    return (letterboxed.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def postprocess(output, score_threshold, iou_threshold, class_map, max_det, r, left, top, w, h):
    o = output.astype(np.float64)
    boxes, scores = o[:4].T, o[4:].T
    best = scores.argmax(axis=1)
    conf = scores[np.arange(len(best)), best]
    candidates = [a for a in range(len(best)) if conf[a] > score_threshold and int(best[a]) in class_map]
    order = sorted(candidates, key=lambda a: -conf[a])  # Python's sort is stable
    xyxy = np.stack([boxes[:, 0] - boxes[:, 2] / 2, boxes[:, 1] - boxes[:, 3] / 2,
                     boxes[:, 0] + boxes[:, 2] / 2, boxes[:, 1] + boxes[:, 3] / 2], axis=1)
    kept = []
    for a in order:
        if len(kept) >= max_det:
            break
        cls = class_map[int(best[a])]
        if all(class_map[int(best[k])] != cls or iou(xyxy[a], xyxy[k]) <= iou_threshold for k in kept):
            kept.append(a)
    dets = []
    for a in kept:
        x1, y1, x2, y2 = xyxy[a]
        img = [min(max((x1 - left) / r, 0.0), w), min(max((y1 - top) / r, 0.0), h),
               min(max((x2 - left) / r, 0.0), w), min(max((y2 - top) / r, 0.0), h)]
        dets.append({"anchor": int(a), "model_class": int(best[a]), "class": class_map[int(best[a])],
                     "score": float(conf[a]), "letterbox_xyxy": [float(v) for v in xyxy[a]],
                     "image_xyxy": [float(v) for v in img]})
    return dets


def picture(w, h, seed):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    # Banded gradients (32 levels) compress to a few kB and still give every anchor its own mean.
    img = np.stack([xx * 8 // w * 32, yy * 8 // h * 32, (xx + yy) * 8 // (w + h) * 32], axis=2).astype(np.uint8)
    for _ in range(60):
        x, y = int(rng.integers(0, w - 40)), int(rng.integers(0, h - 40))
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        cv2.rectangle(img, (x, y), (x + int(rng.integers(20, 200)), y + int(rng.integers(20, 150))), colour, -1)
    return img


def main():
    import onnxruntime as ort

    session = ort.InferenceSession(str(FIXTURES / "yolo_test.onnx"), providers=["CPUExecutionProvider"])
    cases = []
    params = {"score": 0.25, "iou": 0.45, "max_det": 300}
    for name, (w, h, seed) in {"pad_only": (640, 480, 1), "resize": (500, 375, 2)}.items():
        rgb = picture(w, h, seed)
        cv2.imwrite(str(FIXTURES / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        lb, r, left, top = letterbox(rgb)
        if name == "resize":
            cv2.imwrite(str(FIXTURES / f"{name}_letterbox.png"), cv2.cvtColor(lb, cv2.COLOR_RGB2BGR))
        out = session.run(None, {"images": to_tensor(lb)})[0][0]
        out.astype("<f4").tofile(FIXTURES / f"{name}_output.bin")
        dets = postprocess(out, params["score"], params["iou"], COCO_TO_MOT, params["max_det"], r, left, top, w, h)
        cases.append({"name": name, "image": f"{name}.png", "size": [w, h], "output": f"{name}_output.bin",
                      "shape": list(out.shape), "ratio": r, "pad": [left, top], "detections": dets})
    # A dense random output: many candidates, overlaps across classes, exact score ties.
    rng = np.random.default_rng(7)
    dense = np.zeros((84, 200), np.float32)
    dense[0] = rng.uniform(0, 640, 200)
    dense[1] = rng.uniform(0, 640, 200)
    dense[2:4] = rng.uniform(10, 160, (2, 200))
    dense[4:] = rng.uniform(0, 1, (80, 200)) ** 4
    dense[4, ::3] = rng.choice([0.6, 0.7, 0.8], 67)  # many ties on person
    dense.astype("<f4").tofile(FIXTURES / "dense_output.bin")
    for score, iou_t, max_det in [(0.25, 0.45, 300), (0.5, 0.3, 300), (0.1, 0.7, 25)]:
        dets = postprocess(dense, score, iou_t, COCO_TO_MOT, max_det, 1.0, 0, 80, 640, 480)
        cases.append({"name": f"dense_s{score}_i{iou_t}_m{max_det}", "output": "dense_output.bin", "shape": [84, 200],
                      "size": [640, 480], "ratio": 1.0, "pad": [0, 80], "params": {"score": score, "iou": iou_t, "max_det": max_det},
                      "detections": dets})
    fixture = {"generator": "scripts/reference/yolo_postprocess_numpy.py", "numpy": np.__version__, "opencv": cv2.__version__,
               "onnxruntime": ort.__version__, "class_map": {str(k): v for k, v in COCO_TO_MOT.items()},
               "params": params, "cases": cases}
    (FIXTURES / "reference.json").write_text(json.dumps(fixture, indent=1))
    for c in cases:
        print(c["name"], len(c["detections"]), "detections")


if __name__ == "__main__":
    main()
