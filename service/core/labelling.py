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

__all__ = ["Labelling", "Runs", "label_domains", "neighbour_edges"]


@dataclass(frozen=True, eq=False)
class Runs:
    """The runs of some domains and the per-domain reductions over them.

    ``pixels`` holds the flat raster indices of the runs' pixels, run after run; ``starts`` the
    index in ``pixels`` of each run's first pixel; ``domain`` the domain (``0 .. n_domains-1``)
    of each run.  A run's pixels are contiguous in ``pixels``, so every reduction is one
    ``ufunc.reduceat`` over runs and one accumulation over domains.
    """

    pixels: np.ndarray
    starts: np.ndarray
    domain: np.ndarray
    n_domains: int

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.starts, append=len(self.pixels))

    def pixel_counts(self) -> np.ndarray:
        return np.bincount(self.domain, self.lengths, minlength=self.n_domains).astype(np.int64)

    def sum(self, values: np.ndarray) -> np.ndarray:
        """Per-domain sum (float64) of a ``(H, W)`` array over the domain's pixels."""
        if len(self.starts) == 0:
            return np.zeros(self.n_domains)
        per_run = np.add.reduceat(np.take(values.reshape(-1), self.pixels).astype(np.float64), self.starts)
        return np.bincount(self.domain, per_run, minlength=self.n_domains)

    def min_max(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-domain minimum and maximum (float64) of a ``(H, W)`` array, with one gather."""
        flat = np.take(values.reshape(-1), self.pixels)
        extremes = []
        for ufunc, fill in ((np.minimum, np.inf), (np.maximum, -np.inf)):
            out = np.full(self.n_domains, fill, dtype=flat.dtype)  # same dtype: ufunc.at's fast path
            if len(self.starts):
                ufunc.at(out, self.domain, ufunc.reduceat(flat, self.starts))
            extremes.append(out.astype(np.float64))
        return extremes[0], extremes[1]

    def subset(self, domains: np.ndarray) -> Runs:
        """The runs of ``domains`` only, renumbered ``0 .. len(domains)-1`` in that order; the
        reductions then cost what those domains' pixels cost, not the whole frame's."""
        domains = np.asarray(domains, dtype=np.intp)
        position = np.full(self.n_domains, -1, dtype=np.intp)
        position[domains] = np.arange(len(domains))
        runs = np.flatnonzero(position[self.domain] >= 0)
        lengths = self.lengths[runs]
        starts = np.zeros(len(runs), dtype=np.intp)
        np.cumsum(lengths[:-1], out=starts[1:])
        offsets = np.repeat(self.starts[runs] - starts, lengths) + np.arange(int(lengths.sum()))
        return Runs(
            pixels=self.pixels[offsets],
            starts=starts,
            domain=position[self.domain[runs]],
            n_domains=len(domains),
        )


@dataclass(frozen=True, eq=False)
class Labelling:
    """The domains of one frame: ``runs`` of every domain (numbered ``0 .. n_domains-1``) and
    ``run_of_pixel`` (int32 ``(H, W)``), the run of every pixel (-1 where invalid)."""

    shape: tuple[int, int]
    runs: Runs
    run_of_pixel: np.ndarray

    @property
    def n_domains(self) -> int:
        return self.runs.n_domains

    def labels(self) -> np.ndarray:
        """Domain label image, int32 ``(H, W)``: ``-1`` where there is no domain."""
        out = np.full(self.shape[0] * self.shape[1], -1, dtype=np.int32)
        out[self.runs.pixels] = np.repeat(self.runs.domain, self.runs.lengths)
        return out.reshape(self.shape)

    def domain_mask(self, domain: int, box: tuple[int, int, int, int]) -> np.ndarray:
        """Boolean mask of one domain inside the pixel box ``(x0, y0, x1, y1)`` (inclusive)."""
        x0, y0, x1, y1 = box
        runs = self.run_of_pixel[y0 : y1 + 1, x0 : x1 + 1]
        return (runs >= 0) & (self.runs.domain[np.maximum(runs, 0)] == domain)


def neighbour_edges(
    points: PointGrid, valid: np.ndarray, max_distance_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal ``(H, W-1)`` and vertical ``(H-1, W)`` edges: both ends valid and closer than
    ``max_distance_mm`` in 3D (strictly)."""
    limit = np.float32(max_distance_mm) ** 2
    x, y, z = points.x, points.y, points.z

    def close(a: tuple[slice, slice], b: tuple[slice, slice]) -> np.ndarray:
        # dx^2 + dy^2 + dz^2 in float32, in this order, into two reused buffers.
        d = np.subtract(x[a], x[b])
        dist2 = np.multiply(d, d)
        for c in (y, z):
            np.subtract(c[a], c[b], out=d)
            np.multiply(d, d, out=d)
            dist2 += d
        edge = np.less(dist2, limit)
        edge &= valid[a]
        edge &= valid[b]
        return edge

    everything = slice(None)
    horizontal = close((everything, slice(1, None)), (everything, slice(None, -1)))
    vertical = close((slice(1, None), everything), (slice(None, -1), everything))
    return horizontal, vertical


def label_domains(points: PointGrid, valid: np.ndarray, max_distance_mm: float = 50.0) -> Labelling:
    """Label the valid pixels into domains of 3D neighbours closer than ``max_distance_mm``."""
    height, width = valid.shape
    horizontal, vertical = neighbour_edges(points, valid, max_distance_mm)

    # 1. Runs: a valid pixel starts a run unless a horizontal edge joins it to its left
    #    neighbour, and ends one unless a horizontal edge joins it to its right neighbour.
    starts = valid.copy()
    starts[:, 1:] &= ~horizontal
    ends = valid.copy()
    ends[:, :-1] &= ~horizontal
    run_of_pixel = np.cumsum(starts.reshape(-1), dtype=np.int32).reshape(height, width)
    n_runs = int(run_of_pixel[-1, -1])
    run_of_pixel *= valid  # invalid pixels: 0 - 1 = -1
    run_of_pixel -= 1
    pixels = np.flatnonzero(valid)
    # A run is contiguous in raster order, so its length is end - start + 1.
    run_lengths = np.flatnonzero(ends) - np.flatnonzero(starts) + 1
    run_starts = np.zeros(n_runs, dtype=np.intp)
    np.cumsum(run_lengths[:-1], out=run_starts[1:])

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
        runs=Runs(pixels=pixels, starts=run_starts, domain=domain_of_run, n_domains=int(n_domains)),
        run_of_pixel=run_of_pixel,
    )
