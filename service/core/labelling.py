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
from functools import cached_property

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from .backproject import PointGrid

__all__ = ["Labelling", "Runs", "label_domains", "neighbour_edges"]


@dataclass(frozen=True, eq=False)
class Runs:
    """The runs of some domains and the per-domain reductions over them.

    A run is a horizontal segment of one image row: ``first`` holds the flat raster index of its
    first pixel, ``lengths`` its number of pixels and ``domain`` its domain (``0 ..
    n_domains-1``).  ``pixels`` lists the runs' pixels run after run (built on first use) and
    ``starts`` the index in ``pixels`` of each run's first pixel, so a reduction over pixels is
    one ``ufunc.reduceat``.  Choosing runs (:meth:`subset`) costs what the runs cost, not their
    pixels.

    ``domain_starts`` is set when the runs are grouped by domain, domain after domain (as
    :meth:`subset` returns them): the index of each domain's first run.  A domain's pixels are
    then contiguous too and a reduction is one ``ufunc.reduceat`` over domains, whose cost does
    not grow with the number of runs (measured on ``tests/fixtures/office1``, 103 candidate
    domains in 19k runs: 0.22 ms instead of 1.9 ms for a min and a max).
    """

    first: np.ndarray
    lengths: np.ndarray
    domain: np.ndarray
    n_domains: int
    domain_starts: np.ndarray | None = None

    @cached_property
    def starts(self) -> np.ndarray:
        starts = np.zeros(len(self.lengths), dtype=np.intp)
        np.cumsum(self.lengths[:-1], out=starts[1:])
        return starts

    @cached_property
    def pixels(self) -> np.ndarray:
        """Flat raster indices of the runs' pixels, run after run."""
        total = int(self.lengths.sum())
        return np.repeat(self.first - self.starts, self.lengths) + np.arange(total)

    @property
    def last(self) -> np.ndarray:
        """Flat raster index of each run's last pixel."""
        return self.first + self.lengths - 1

    def pixel_counts(self) -> np.ndarray:
        return np.bincount(self.domain, self.lengths, minlength=self.n_domains).astype(np.int64)

    def per_domain(self, ufunc: np.ufunc, per_run: np.ndarray) -> np.ndarray:
        """Reduce one value per run to one per domain with ``ufunc`` (``np.minimum``, ``np.maximum``
        or ``np.add``); ``per_run`` is in run order.  Needs at least one run per domain."""
        if self.n_domains == 0:
            return per_run[:0]
        if self.domain_starts is not None:
            return ufunc.reduceat(per_run, self.domain_starts)
        if ufunc is np.add:
            return np.bincount(self.domain, per_run, minlength=self.n_domains)
        out = np.empty(self.n_domains, dtype=per_run.dtype)
        out[self.domain[::-1]] = per_run[::-1]  # some run of each domain, so that ufunc.at is exact
        ufunc.at(out, self.domain, per_run)
        return out

    def _reduce(self, ufunc: np.ufunc, flat: np.ndarray) -> np.ndarray:
        """Per-domain reduction of the gathered pixel values ``flat`` (in ``pixels`` order)."""
        if self.n_domains == 0:
            return flat[:0]
        if self.domain_starts is not None:
            return ufunc.reduceat(flat, self.starts[self.domain_starts])
        return self.per_domain(ufunc, ufunc.reduceat(flat, self.starts))

    def sum(self, values: np.ndarray) -> np.ndarray:
        """Per-domain sum (float64) of a ``(H, W)`` array over the domain's pixels."""
        flat = np.take(values.reshape(-1), self.pixels).astype(np.float64)
        return self._reduce(np.add, flat).astype(np.float64)

    def min_max(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-domain minimum and maximum (float64) of a ``(H, W)`` array, with one gather."""
        flat = np.take(values.reshape(-1), self.pixels)
        return (
            self._reduce(np.minimum, flat).astype(np.float64),
            self._reduce(np.maximum, flat).astype(np.float64),
        )

    def subset(self, domains: np.ndarray) -> Runs:
        """The runs of ``domains`` only, renumbered ``0 .. len(domains)-1`` in that order and
        grouped by domain; the reductions then cost what those domains' pixels cost, not the
        whole frame's."""
        domains = np.asarray(domains, dtype=np.intp)
        # uint16 keys take numpy's radix sort (0.08 ms for 19k runs, against 0.8 ms for intp).
        key = np.uint16 if len(domains) < np.iinfo(np.uint16).max else np.intp
        position = np.full(self.n_domains, np.iinfo(key).max, dtype=key)
        position[domains] = np.arange(len(domains))
        if not np.array_equal(position[domains], np.arange(len(domains))):
            raise ValueError("Runs.subset: the domains must be distinct")
        kept = np.flatnonzero(position[self.domain] != np.iinfo(key).max)
        runs = kept[np.argsort(position[self.domain[kept]], kind="stable")]
        new_domain = position[self.domain[runs]].astype(np.intp)
        return Runs(
            first=self.first[runs],
            lengths=self.lengths[runs],
            domain=new_domain,
            n_domains=len(domains),
            domain_starts=np.searchsorted(new_domain, np.arange(len(domains))),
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
    ``max_distance_mm`` in 3D (strictly).

    Two pixels of one row share ``kv`` (``y = kv z``), so their ``dy^2 + dz^2`` is
    ``(1 + kv^2) dz^2``; two of one column share ``ku`` likewise.  The squared distance is then
    two differences and one scaled square instead of three squares: 1.17 ms instead of 1.48 ms
    on a 640x480 frame, and the same edges on every real frame of ``bench/bench_core.py``
    (float32, as before; the brute-force test compares against float64).
    """
    limit = np.float32(max_distance_mm) ** 2
    z = points.z

    def close(
        across: np.ndarray, a: tuple[slice, slice], b: tuple[slice, slice], scale: np.ndarray
    ) -> np.ndarray:
        d = np.subtract(across[a], across[b])
        dist2 = np.multiply(d, d)
        np.subtract(z[a], z[b], out=d)
        np.multiply(d, d, out=d)
        d *= scale
        dist2 += d
        edge = np.less(dist2, limit)
        edge &= valid[a]
        edge &= valid[b]
        return edge

    everything = slice(None)
    row_scale = (1 + points.kv * points.kv).astype(np.float32)  # (H, 1)
    column_scale = (1 + points.ku * points.ku).astype(np.float32)  # (1, W)
    horizontal = close(points.x, (everything, slice(1, None)), (everything, slice(None, -1)), row_scale)
    vertical = close(points.y, (slice(1, None), everything), (slice(None, -1), everything), column_scale)
    return horizontal, vertical


def label_domains(points: PointGrid, valid: np.ndarray, max_distance_mm: float = 50.0) -> Labelling:
    """Label the valid pixels into domains of 3D neighbours closer than ``max_distance_mm``."""
    height, width = valid.shape
    horizontal, vertical = neighbour_edges(points, valid, max_distance_mm)

    # 1. Runs: a valid pixel starts a run unless a horizontal edge joins it to its left
    #    neighbour; a run is contiguous in raster order, so it ends where the next one starts.
    joined_left = np.zeros((height, width), dtype=bool)
    joined_left[:, 1:] = horizontal
    pixels = np.flatnonzero(valid)
    run_starts = np.flatnonzero(~joined_left.reshape(-1)[pixels])
    run_lengths = np.diff(run_starts, append=len(pixels))
    n_runs = len(run_starts)
    run_of_pixel = np.full(height * width, -1, dtype=np.int32)  # (a scatter: 2x faster than a cumsum)
    run_of_pixel[pixels] = np.repeat(np.arange(n_runs, dtype=np.int32), run_lengths)
    run_of_pixel = run_of_pixel.reshape(height, width)

    # 2. Vertical edges between runs; skip one that continues a stretch joining the same two runs.
    keep = vertical.copy()
    keep[:, 1:] &= ~(vertical[:, :-1] & horizontal[:-1] & horizontal[1:])
    edge_pixels = np.flatnonzero(keep)
    flat_runs = run_of_pixel.reshape(-1)
    upper = flat_runs[edge_pixels]
    lower = flat_runs[edge_pixels + width]

    # 3. Connected components of the run graph.  Run numbers grow in raster order, so ``upper``
    #    is sorted and the graph's CSR row pointers are a cumulative count (no COO sort).
    if n_runs == 0:
        domain_of_run = np.zeros(0, dtype=np.int32)
        n_domains = 0
    else:
        row_pointers = np.zeros(n_runs + 1, dtype=np.int32)
        np.cumsum(np.bincount(upper, minlength=n_runs), out=row_pointers[1:])
        # float64 weights: csgraph's own dtype, so it does not convert a copy (0.69 ms instead
        # of 0.95 ms on office1's 33k runs).
        graph = csr_matrix((np.ones(len(upper)), lower, row_pointers), shape=(n_runs, n_runs))
        n_domains, domain_of_run = connected_components(graph, directed=False)
        domain_of_run = domain_of_run.astype(np.int32)
    return Labelling(
        shape=(height, width),
        runs=Runs(
            first=pixels[run_starts], lengths=run_lengths, domain=domain_of_run, n_domains=int(n_domains)
        ),
        run_of_pixel=run_of_pixel,
    )
