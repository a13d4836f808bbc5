"""Exact 50 mm 3D-neighbour labelling (paper §2.1).

Two 4-neighbour pixels are joined when both have a reading and their 3D Euclidean distance is
below ``max_distance_mm``; a domain is a connected component of that graph.  This is computed
exactly (no edge is dropped or approximated):

1. Horizontal edges join pixels of one row into *runs* (maximal horizontal segments).
2. Vertical edges join runs of neighbouring rows.  Of a stretch of vertical edges between the
   same two runs only the first is kept, so the run graph stays small.
3. The connected components of the run graph (``scipy.sparse.csgraph``) are the domains.

Per-domain sums, minima and maxima are then reduced run by run (``ufunc.reduceat`` over the
contiguous pixels of each run), never pixel by pixel in Python.  The brute-force reference in
``tests/test_labelling.py`` checks the partition on random depth images.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from .backproject import PointGrid

__all__ = ["Labelling", "label_domains"]


@dataclass(frozen=True, eq=False)
class Labelling:
    """The domains of one frame, in run form.

    ``run_of_pixel`` (int32 ``(H, W)``) is the run index of every pixel (-1 where invalid);
    ``domain_of_run`` (int32 ``(n_runs,)``) the domain index of every run; ``run_starts``
    the index of each run's first pixel in ``pixels`` (the flat indices of valid pixels, in
    raster order).  Domains are numbered ``0 .. n_domains - 1``.
    """

    shape: tuple[int, int]
    pixels: np.ndarray
    run_starts: np.ndarray
    run_of_pixel: np.ndarray
    domain_of_run: np.ndarray
    n_domains: int

    def labels(self) -> np.ndarray:
        """Domain label image, int32 ``(H, W)``: ``-1`` where there is no domain."""
        out = np.full(self.shape[0] * self.shape[1], -1, dtype=np.int32)
        run_index = np.repeat(
            np.arange(len(self.run_starts)), np.diff(self.run_starts, append=len(self.pixels))
        )
        out[self.pixels] = self.domain_of_run[run_index]
        return out.reshape(self.shape)

    def domain_mask(self, domain: int, box: tuple[int, int, int, int]) -> np.ndarray:
        """Boolean mask of one domain inside the pixel box ``(x0, y0, x1, y1)`` (inclusive)."""
        x0, y0, x1, y1 = box
        runs = self.run_of_pixel[y0 : y1 + 1, x0 : x1 + 1]
        return (runs >= 0) & (self.domain_of_run[np.maximum(runs, 0)] == domain)

    def reduce(self, values: np.ndarray, how: str) -> np.ndarray:
        """Per-domain ``"sum"``, ``"min"`` or ``"max"`` of a ``(H, W)`` array over its pixels."""
        flat = values.reshape(-1)[self.pixels]
        if how == "sum":
            per_run = np.add.reduceat(flat.astype(np.float64), self.run_starts)
            return np.bincount(self.domain_of_run, per_run, minlength=self.n_domains)
        ufunc = {"min": np.minimum, "max": np.maximum}[how]
        per_run = ufunc.reduceat(flat, self.run_starts)
        fill = np.inf if how == "min" else -np.inf
        out = np.full(self.n_domains, fill, dtype=per_run.dtype)  # same dtype: ufunc.at's fast path
        ufunc.at(out, self.domain_of_run, per_run)
        return out.astype(np.float64)

    def pixel_counts(self) -> np.ndarray:
        run_lengths = np.diff(self.run_starts, append=len(self.pixels))
        return np.bincount(self.domain_of_run, run_lengths, minlength=self.n_domains).astype(np.int64)


def neighbour_edges(
    points: PointGrid, valid: np.ndarray, max_distance_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal ``(H, W-1)`` and vertical ``(H-1, W)`` edges: both ends valid and closer than
    ``max_distance_mm`` in 3D (strictly)."""
    limit = np.float32(max_distance_mm) ** 2
    x, y, z = points.x, points.y, points.z

    def close(a: tuple[slice, slice], b: tuple[slice, slice]) -> np.ndarray:
        dx = x[a] - x[b]
        dy = y[a] - y[b]
        dz = z[a] - z[b]
        dist2 = dx * dx
        dist2 += dy * dy
        dist2 += dz * dz
        return (dist2 < limit) & valid[a] & valid[b]

    everything = slice(None)
    horizontal = close((everything, slice(1, None)), (everything, slice(None, -1)))
    vertical = close((slice(1, None), everything), (slice(None, -1), everything))
    return horizontal, vertical


def label_domains(points: PointGrid, valid: np.ndarray, max_distance_mm: float = 50.0) -> Labelling:
    """Label the valid pixels into domains of 3D neighbours closer than ``max_distance_mm``."""
    height, width = valid.shape
    horizontal, vertical = neighbour_edges(points, valid, max_distance_mm)

    # 1. Runs: a valid pixel starts a run unless a horizontal edge joins it to its left neighbour.
    starts = valid.copy()
    starts[:, 1:] &= ~horizontal
    run_of_pixel = np.cumsum(starts.reshape(-1), dtype=np.int32).reshape(height, width) - 1
    run_of_pixel[~valid] = -1
    n_runs = int(run_of_pixel.max()) + 1 if valid.any() else 0
    pixels = np.flatnonzero(valid)
    run_starts = np.flatnonzero(starts.reshape(-1)[pixels])

    # 2. Vertical edges between runs; skip one that continues a stretch joining the same two runs.
    keep = vertical.copy()
    keep[:, 1:] &= ~(vertical[:, :-1] & horizontal[:-1] & horizontal[1:])
    edge_pixels = np.flatnonzero(keep)
    flat_runs = run_of_pixel.reshape(-1)
    upper = flat_runs[edge_pixels]
    lower = flat_runs[edge_pixels + width]

    # 3. Connected components of the run graph.
    if n_runs == 0:
        domain_of_run = np.zeros(0, dtype=np.int32)
        n_domains = 0
    else:
        graph = csr_matrix((np.ones(len(upper), dtype=np.int8), (upper, lower)), shape=(n_runs, n_runs))
        n_domains, domain_of_run = connected_components(graph, directed=False)
        domain_of_run = domain_of_run.astype(np.int32)
    return Labelling(
        shape=(height, width),
        pixels=pixels,
        run_starts=run_starts,
        run_of_pixel=run_of_pixel,
        domain_of_run=domain_of_run,
        n_domains=int(n_domains),
    )
