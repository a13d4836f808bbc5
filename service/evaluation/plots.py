"""Accuracy-threshold plots (paper Fig. 8) drawn with OpenCV: no plotting dependency."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

__all__ = ["plot_curves"]

# BGR, as cv2.imwrite expects
COLOURS = ((180, 80, 20), (40, 140, 40), (30, 30, 200), (0, 150, 220))
WIDTH, HEIGHT = 720, 480
LEFT, RIGHT, TOP, BOTTOM = 70, 20, 50, 60


def _text(image: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.45, colour=(0, 0, 0)) -> None:
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def plot_curves(
    path: Path,
    title: str,
    series: Sequence[tuple[str, np.ndarray, np.ndarray]],
    *,
    xlabel: str = "threshold",
    marker: float | None = None,
    marker_label: str = "",
    message: str = "",
) -> None:
    """Write a PNG of curves ``(name, x, y)`` with x and y in [0, 1].

    ``marker`` draws a vertical line (the model's threshold); ``message`` replaces the plot
    area's content (e.g. why a curve is not available).  NaN points are left out.
    """
    image = np.full((HEIGHT, WIDTH, 3), 255, dtype=np.uint8)
    x0, y0, x1, y1 = LEFT, TOP, WIDTH - RIGHT, HEIGHT - BOTTOM

    def to_px(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.stack([x0 + x * (x1 - x0), y1 - y * (y1 - y0)], axis=-1).round().astype(np.int32)

    for tick in np.linspace(0, 1, 11):
        px = round(x0 + tick * (x1 - x0))
        py = round(y1 - tick * (y1 - y0))
        cv2.line(image, (px, y0), (px, y1), (230, 230, 230), 1)
        cv2.line(image, (x0, py), (x1, py), (230, 230, 230), 1)
        _text(image, f"{tick:.1f}", (px - 10, y1 + 18))
        _text(image, f"{tick:.1f}", (x0 - 32, py + 5))
    cv2.rectangle(image, (x0, y0), (x1, y1), (0, 0, 0), 1)
    _text(image, title, (x0, 30), 0.6)
    _text(image, xlabel, ((x0 + x1) // 2 - 30, HEIGHT - 20), 0.5)
    if message:
        _text(image, message, (x0 + 20, (y0 + y1) // 2), 0.55, (0, 0, 160))
    else:
        for n, (name, x, y) in enumerate(series):
            colour = COLOURS[n % len(COLOURS)]
            x = np.asarray(x, dtype=np.float64)
            y = np.asarray(y, dtype=np.float64)
            ok = np.isfinite(x) & np.isfinite(y)
            if ok.sum() >= 2:
                cv2.polylines(image, [to_px(x[ok], y[ok]).reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
            ly = y0 + 20 + 20 * n
            cv2.line(image, (x1 - 190, ly - 4), (x1 - 160, ly - 4), colour, 2)
            _text(image, name, (x1 - 150, ly))
        if marker is not None:
            px = round(x0 + marker * (x1 - x0))
            cv2.line(image, (px, y0), (px, y1), (120, 120, 120), 1, cv2.LINE_AA)
            _text(image, marker_label or f"{marker:.2f}", (px + 4, y1 - 8), 0.45, (90, 90, 90))
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write plot {path}")
