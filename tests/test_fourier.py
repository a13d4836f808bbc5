"""P-type Fourier descriptors (§2.2, eqs 1-3) and the outlines they describe."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.core.config import DetectorConfig
from service.core.contour import ContourError, outer_contour, shape_outline, signed_area
from service.core.features import silhouette_shape_features
from service.core.fourier import p_type_descriptors, resample_curve


def person_like_mask(scale: int = 1) -> np.ndarray:
    """A head on shoulders on a torso, drawn at ``scale``."""
    mask = np.zeros((120 * scale, 80 * scale), dtype=bool)
    yy, xx = np.mgrid[: mask.shape[0], : mask.shape[1]]
    mask |= (xx - 40 * scale) ** 2 + (yy - 20 * scale) ** 2 < (12 * scale) ** 2
    mask[30 * scale : 110 * scale, 15 * scale : 65 * scale] = True
    mask[30 * scale : 36 * scale, 10 * scale : 70 * scale] = True
    return mask


def ellipse(n: int, a: float, b: float) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([a * np.cos(t), b * np.sin(t)], axis=1)


def test_circle_has_single_coefficient() -> None:
    # A circle traversed once: w(j) = i exp(2 pi i j/n), so only c(1) is non-zero, |c(1)| = 1.
    features = p_type_descriptors(ellipse(400, 10.0, 10.0), closed=True, order=5, n_segments=512)
    c = features[:10] + 1j * features[10:]
    k = np.r_[-5:0, 1:6]
    assert abs(c[k == 1][0]) == pytest.approx(1.0, abs=1e-3)
    assert np.abs(c[k != 1]).max() < 1e-3


def plain_p_type_descriptors(
    points: np.ndarray, *, closed: bool, order: int, step: float, n_segments: int
) -> np.ndarray:
    """Eqs 1-3 written out plainly (the implementation before it was tuned for speed)."""
    curve = np.asarray(points, dtype=np.float64)
    if closed:
        curve = np.vstack([curve, curve[:1]])
    seg = np.hypot(*np.diff(curve, axis=0).T)
    curve, seg = np.vstack([curve[:1], curve[1:][seg > 0]]), seg[seg > 0]
    length = float(seg.sum())
    n = n_segments if n_segments > 0 else max(round(length / step), 1)
    if n <= 2 * order:
        n = 2 * order + 1
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, length, n + 1)
    z = np.interp(s, arc, curve[:, 0]) + 1j * np.interp(s, arc, curve[:, 1])  # eq 1
    delta = float(np.sum(np.abs(np.diff(z)))) / n
    spectrum = np.fft.fft(np.diff(z) / delta) / n  # eqs 2, 3
    c = spectrum[np.concatenate([np.arange(-order, 0), np.arange(1, order + 1)]) % n]
    return np.concatenate([c.real, c.imag])


@pytest.mark.parametrize("n_segments", [0, 256])
def test_descriptors_are_the_plain_computation_bit_for_bit(n_segments: int) -> None:
    # Integer outlines as contour.py makes them, and float curves with repeated points.
    rng = np.random.default_rng(11)
    curves = [outer_contour(person_like_mask(scale)) for scale in (1, 2)]
    for _ in range(20):
        curve = np.cumsum(rng.normal(0.0, 2.0, (int(rng.integers(3, 300)), 2)), axis=0)
        curve[rng.random(len(curve)) < 0.1] = curve[0]
        curves += [curve, np.round(curve).astype(np.int32)]
    for curve in curves:
        for closed in (True, False):
            for order in (20, 3):
                got = p_type_descriptors(curve, closed=closed, order=order, n_segments=n_segments)
                plain = plain_p_type_descriptors(
                    curve, closed=closed, order=order, step=0.1, n_segments=n_segments
                )
                assert got.tobytes() == plain.tobytes()


def test_feature_count_is_4n() -> None:
    assert p_type_descriptors(ellipse(100, 5, 3), closed=True, order=20).shape == (80,)


@settings(max_examples=40, deadline=None)
@given(
    dx=st.floats(-1e3, 1e3),
    dy=st.floats(-1e3, 1e3),
    scale=st.floats(0.2, 20.0),
    closed=st.booleans(),
)
def test_invariant_to_translation_and_scale(dx: float, dy: float, scale: float, closed: bool) -> None:
    curve = ellipse(90, 30.0, 12.0) + np.array([0.0, 0.3]) * np.arange(90)[:, None]
    reference = p_type_descriptors(curve, closed=closed, order=20, n_segments=256)
    moved = p_type_descriptors(curve * scale + np.array([dx, dy]), closed=closed, order=20, n_segments=256)
    np.testing.assert_allclose(moved, reference, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(shift=st.integers(0, 10_000))
def test_closed_outline_is_invariant_to_the_start_point(shift: int) -> None:
    # The design claims start-point invariance for closed outlines through the canonical start
    # (top-most, then left-most point): a rotated point list gives the same descriptors.
    contour = outer_contour(person_like_mask())
    rolled = np.roll(contour, shift % len(contour), axis=0)
    canonical_start = np.lexsort((rolled[:, 0], rolled[:, 1]))[0]
    restarted = np.roll(rolled, -canonical_start, axis=0)
    np.testing.assert_array_equal(restarted, contour)
    np.testing.assert_allclose(
        p_type_descriptors(restarted, closed=True, n_segments=256),
        p_type_descriptors(contour, closed=True, n_segments=256),
    )


def test_outer_contour_starts_top_left_and_runs_clockwise() -> None:
    contour = outer_contour(person_like_mask())
    top = contour[:, 1].min()
    assert contour[0, 1] == top and contour[0, 0] == contour[contour[:, 1] == top, 0].min()
    assert signed_area(contour) > 0


@pytest.mark.parametrize(("kind", "tolerance"), [("open", 0.05), ("closed", 0.12)])
def test_silhouette_features_are_scale_invariant(kind: str, tolerance: float) -> None:
    # Pixel staircases and the canonical start pixel (a phase factor for high k) differ between
    # scales, so rasterised silhouettes agree closely, not exactly; measured 0.019 (open) and
    # 0.085 (closed) relative difference between scales 4 and 8.
    config = DetectorConfig(contour=kind, resample_points=256, dilation_px=1)  # type: ignore[arg-type]
    small, _ = silhouette_shape_features(person_like_mask(4), config)
    large, _ = silhouette_shape_features(person_like_mask(8), config)
    assert np.linalg.norm(small - large) < tolerance * np.linalg.norm(small)


def test_open_outline_goes_from_left_end_of_cut_over_the_top() -> None:
    mask = person_like_mask()
    rows = np.flatnonzero(mask.any(axis=1))
    upper = mask & (np.arange(mask.shape[0])[:, None] < (rows[0] + rows[-1]) / 2)
    outline = shape_outline(mask, upper, dilation_px=3, kind="open")
    assert outline[0, 0] < outline[-1, 0]  # left end to right end
    assert outline[:, 1].min() < rows[0]  # it passes over the (dilated) top of the head
    assert outline[0, 1] > 40 and outline[-1, 1] > 40  # both ends are down at the cut


def test_few_point_contours_are_rejected() -> None:
    with pytest.raises(ValueError, match="fewer than 3 distinct points"):
        p_type_descriptors(np.array([[1.0, 1.0], [1.0, 1.0]]), closed=True)
    with pytest.raises(ValueError, match="fewer than 3 distinct points"):
        p_type_descriptors(np.array([[0.0, 0.0], [1.0, 0.0]]), closed=False)


def test_bad_curves_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"shape \(K, 2\)"):
        resample_curve(np.zeros((5, 3)), closed=True)
    with pytest.raises(ValueError, match="NaN"):
        resample_curve(np.array([[0.0, 0.0], [np.nan, 1.0], [2.0, 2.0]]), closed=True)
    with pytest.raises(ContourError, match="empty"):
        outer_contour(np.zeros((5, 5), dtype=bool))
    with pytest.raises(ValueError, match="non-empty"):
        silhouette_shape_features(np.zeros((5, 5), dtype=bool), DetectorConfig())
