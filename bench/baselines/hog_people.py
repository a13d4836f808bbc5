"""OpenCV's HOG+SVM people detector (Dalal & Triggs; OpenCV 4.x only), the paper's HOG+SVM row.

Runs in its own environment (``bench/baselines/setup.sh`` makes ``bench/baselines/.venv`` with
``opencv-python-headless<5``): it imports nothing of the service.  Reads one JSON object on
stdin, ``{"frames": [{"id": "...", "image": "/path.png"}, ...], "win_stride": 8, "padding": 8,
"scale": 1.05, "hit_threshold": 0.0, "group_threshold": 2}``, and prints one JSON line per
frame: ``{"id", "boxes": [[x0, y0, x1, y1], ...] (inclusive pixels), "weights": [...], "ms"}``,
where ``ms`` is the wall time of ``detectMultiScale`` alone (the image is read before the clock
starts), after one untimed warm-up call on the first image.

    bench/baselines/.venv/bin/python bench/baselines/hog_people.py < request.json

OpenCV's default detector is trained on INRIA pedestrians, 64x128 windows of whole upright
people; the paper trained its HOG+SVM on NICTA upper halves.  Neither was trained on depth.
"""

from __future__ import annotations

import json
import sys
import time

import cv2
import numpy as np


def main() -> int:
    request = json.load(sys.stdin)
    cv2.setNumThreads(1)
    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    stride = int(request.get("win_stride", 8))
    padding = int(request.get("padding", 8))
    options = {
        "winStride": (stride, stride),
        "padding": (padding, padding),
        "scale": float(request.get("scale", 1.05)),
        "hitThreshold": float(request.get("hit_threshold", 0.0)),
        "groupThreshold": int(request.get("group_threshold", 2)),
    }
    warmed = False
    for item in request["frames"]:
        image = cv2.imread(item["image"], cv2.IMREAD_COLOR)
        if image is None:
            print(json.dumps({"id": item["id"], "error": f"cannot read {item['image']}"}), flush=True)
            continue
        if not warmed:
            hog.detectMultiScale(image, **options)
            warmed = True
        start = time.perf_counter()
        rects, weights = hog.detectMultiScale(image, **options)
        ms = (time.perf_counter() - start) * 1000.0
        boxes = [
            [int(x), int(y), int(x + w - 1), int(y + h - 1)]
            for x, y, w, h in np.asarray(rects).reshape(-1, 4)
        ]
        print(
            json.dumps(
                {
                    "id": item["id"],
                    "boxes": boxes,
                    "weights": np.asarray(weights).reshape(-1).tolist(),
                    "ms": ms,
                }
            ),
            flush=True,
        )
    print(
        json.dumps(
            {
                "opencv": cv2.__version__,
                "options": {k: list(v) if isinstance(v, tuple) else v for k, v in options.items()},
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
