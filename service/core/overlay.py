"""Overlay image: each domain's contour coloured by its memberships, with their values."""

from __future__ import annotations

import cv2
import numpy as np

from .results import Detection

__all__ = ["draw_overlay"]

# BGR-free: colours are RGB because frames are RGB.
_HUMAN = (40, 200, 40)
_TARGET = (255, 200, 0)
_OTHER = (220, 40, 40)


def _depth_to_gray(depth: np.ndarray) -> np.ndarray:
    valid = depth > 0
    scaled = np.zeros(depth.shape, dtype=np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        scaled[valid] = (255 - 200 * (depth[valid].clip(lo, hi) - lo) / max(hi - lo, 1.0)).astype(np.uint8)
    return np.repeat(scaled[:, :, None], 3, axis=2)


def draw_overlay(detection: Detection, depth: np.ndarray, color: np.ndarray | None = None) -> np.ndarray:
    """RGB ``uint8`` image: the colour frame (or the depth as gray) with every gated domain's
    contour drawn green (human), yellow (target) or red (non-human), labelled with ``human``
    and ``target`` memberships."""
    canvas = (color if color is not None else _depth_to_gray(depth)).copy()
    for domain in detection.domains:
        colour = _TARGET if domain.is_target else _HUMAN if domain.is_human else _OTHER
        cv2.polylines(canvas, [domain.contour.reshape(-1, 1, 2).astype(np.int32)], True, colour, 2)
        label = f"#{domain.id} h={domain.human:.2f}"
        if domain.target is not None:
            label += f" t={domain.target:.2f}"
        x0, y0 = domain.box[0], max(domain.box[1] - 4, 10)
        cv2.putText(canvas, label, (x0, y0), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(canvas, label, (x0, y0), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    return canvas
