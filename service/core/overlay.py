"""Overlay image: each domain's contour coloured by its memberships, with their values.

One drawing, two painters: :func:`draw_overlay` (``?overlay=png``, ``fcm-people detect
--overlay``) paints with OpenCV, and the live view's page (``service/static/view.js``) paints
on a canvas from the same contour data, the same :func:`domain_kind` and :func:`domain_label`
(computed here and sent with each frame) and the same :func:`overlay_style` (sent when the page
connects), so the two differ only in the font's rasterisation.

Conventions
-----------
- Colours are RGB (frames are RGB), from the Okabe & Ito palette, safe for the common colour
  vision deficiencies: **orange** for a domain matching a target, **sky blue** for a human, a
  neutral **light grey** for the other gated domains.  Colour is never the only cue: the line
  width grows with the kind (1, 2, 4 px at 480 rows) and the label says "match".
- Every line is drawn over a black halo two pixels wider, so it reads on light and dark
  backgrounds alike; labels are black text on a box of the domain's colour.
- Sizes scale with the image height (``rows / 480``): a label's capital letters are
  ``rows / 32`` pixels high (15 px at 480 rows), never less than 12.

References
----------
M. Okabe and K. Ito, "Color Universal Design (CUD): how to make figures and presentations that
are friendly to colorblind people", 2008, https://jfly.uni-koeln.de/color/
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import cv2
import numpy as np

from .results import Detection

__all__ = [
    "COLOURS",
    "WIDTHS",
    "DomainKind",
    "depth_to_rgb",
    "domain_kind",
    "domain_label",
    "draw_contour",
    "draw_overlay",
    "label_px",
    "line_scale",
    "overlay_style",
]

DomainKind = Literal["target", "human", "other"]

# RGB, Okabe & Ito (2008): orange, sky blue; light grey for the domains judged non-human.
COLOURS: dict[DomainKind, tuple[int, int, int]] = {
    "target": (230, 159, 0),
    "human": (86, 180, 233),
    "other": (200, 200, 200),
}
WIDTHS: dict[DomainKind, int] = {"target": 4, "human": 2, "other": 1}  # px at 480 rows
HALO = (0, 0, 0)
HALO_EXTRA = 2  # px the black halo is wider than the line
TEXT = (0, 0, 0)
_REFERENCE_ROWS = 480
_LABEL_FRACTION = 1 / 32  # label cap height / image rows
_LABEL_MIN_PX = 12
_HERSHEY_CAP_PX = 22.0  # cap height of FONT_HERSHEY_SIMPLEX at scale 1


def domain_kind(is_human: bool, is_target: bool | None) -> DomainKind:
    """How a domain is drawn: ``"target"`` when it matches a target, else ``"human"`` or ``"other"``."""
    if is_target:
        return "target"
    return "human" if is_human else "other"


def domain_label(
    domain_id: int,
    human: float,
    target_name: str | None = None,
    target: float | None = None,
    is_target: bool | None = None,
) -> list[str]:
    """The label's lines: ``"#3 human 0.93"``, then for a domain scored against targets the
    best one, ``"navy 0.81 match"`` (or ``"navy 0.32"`` when it does not match)."""
    lines = [f"#{domain_id} human {human:.2f}"]
    if target_name is not None and target is not None:
        lines.append(f"{target_name} {target:.2f}" + (" match" if is_target else ""))
    return lines


def line_scale(rows: int) -> float:
    """The factor applied to line widths for an image of ``rows`` rows."""
    return max(1.0, rows / _REFERENCE_ROWS)


def label_px(rows: int) -> int:
    """The cap height, in pixels, of a label's text on an image of ``rows`` rows."""
    return max(_LABEL_MIN_PX, round(rows * _LABEL_FRACTION))


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#" + "".join(f"{v:02x}" for v in rgb)


def overlay_style() -> dict[str, Any]:
    """The drawing's constants as JSON for the live view's page (colours as ``#rrggbb``)."""
    return {
        "colours": {kind: _hex(rgb) for kind, rgb in COLOURS.items()},
        "widths": dict(WIDTHS),
        "halo": _hex(HALO),
        "halo_extra": HALO_EXTRA,
        "text": _hex(TEXT),
        "reference_rows": _REFERENCE_ROWS,
        "label_fraction": _LABEL_FRACTION,
        "label_min_px": _LABEL_MIN_PX,
    }


def depth_to_rgb(depth: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 grey rendering of a depth image: near is light, far is dark (the 1st
    to 99th percentile of the valid readings span 255 to 55), no reading is black."""
    valid = depth > 0
    scaled = np.zeros(depth.shape, dtype=np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        scaled[valid] = (255 - 200 * (depth[valid].clip(lo, hi) - lo) / max(hi - lo, 1.0)).astype(np.uint8)
    return np.repeat(scaled[:, :, None], 3, axis=2)


def _draw_label(canvas: np.ndarray, lines: list[str], x: int, y: int, colour: tuple[int, int, int]) -> None:
    """Black text on a box of ``colour``; the box's bottom-left corner at ``(x, y)``, kept inside."""
    rows, cols = canvas.shape[:2]
    px = label_px(rows)
    scale = px / _HERSHEY_CAP_PX
    thickness = max(1, round(px / 8))
    pad = max(2, px // 3)
    line_h = px + 2 * pad
    width = max(cv2.getTextSize(line, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)[0][0] for line in lines)
    box_w, box_h = width + 2 * pad, line_h * len(lines)
    x = int(min(max(x, 0), max(cols - box_w, 0)))
    top = int(min(max(y - box_h, 0), max(rows - box_h, 0)))
    cv2.rectangle(canvas, (x, top), (x + box_w - 1, top + box_h - 1), colour, cv2.FILLED)
    cv2.rectangle(canvas, (x, top), (x + box_w - 1, top + box_h - 1), HALO, 1)
    for i, line in enumerate(lines):
        baseline = top + i * line_h + pad + px
        cv2.putText(
            canvas, line, (x + pad, baseline), cv2.FONT_HERSHEY_SIMPLEX, scale, TEXT, thickness, cv2.LINE_AA
        )


def draw_contour(canvas: np.ndarray, contour: np.ndarray, kind: DomainKind) -> None:
    """One closed contour (int ``(K, 2)`` ``[x, y]``) of ``kind`` on ``canvas``, in place."""
    width = max(1, round(WIDTHS[kind] * line_scale(canvas.shape[0])))
    points = [np.asarray(contour).reshape(-1, 1, 2).astype(np.int32)]
    cv2.polylines(canvas, points, True, HALO, width + HALO_EXTRA, cv2.LINE_AA)
    cv2.polylines(canvas, points, True, COLOURS[kind], width, cv2.LINE_AA)


def draw_overlay(detection: Detection, depth: np.ndarray, color: np.ndarray | None = None) -> np.ndarray:
    """RGB ``uint8`` image: the colour frame (or the depth in grey, :func:`depth_to_rgb`) with
    every gated domain's contour drawn and labelled as the module docstring says; domains
    matching a target are drawn last, on top."""
    canvas = np.array(color if color is not None else depth_to_rgb(depth), dtype=np.uint8, copy=True)
    order: Mapping[DomainKind, int] = {"other": 0, "human": 1, "target": 2}
    domains = sorted(detection.domains, key=lambda d: order[domain_kind(d.is_human, d.is_target)])
    for domain in domains:
        draw_contour(canvas, domain.contour, domain_kind(domain.is_human, domain.is_target))
    for domain in domains:
        kind = domain_kind(domain.is_human, domain.is_target)
        lines = domain_label(domain.id, domain.human, domain.target_name, domain.target, domain.is_target)
        _draw_label(canvas, lines, domain.box[0], domain.box[1] - 2, COLOURS[kind])
    return canvas
