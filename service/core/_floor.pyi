# Types of the compiled floor-fit loops (_floor.pyx), for mypy.
from typing import Any

import numpy as np

# float32 scalars are passed as they are (the kernels take C doubles or floats)
Real = float | np.floating[Any]

KERNEL_VERSION: int

def sample(
    raw: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
    max_depth_mm: int,
    below_centre: np.ndarray,
    xyz: np.ndarray,
    valid: np.ndarray,
    down: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray]: ...
def compress(xyz: np.ndarray, mask: np.ndarray) -> np.ndarray: ...
def seed_span(voters: np.ndarray, rows: int, cols: int) -> tuple[int, int]: ...
def seeds(
    xyz: np.ndarray,
    valid: np.ndarray,
    voters: np.ndarray,
    cols: int,
    first: int,
    last: int,
    sin2: Real,
    along: np.ndarray | None,
    out: np.ndarray,
) -> None: ...
def hypotheses(
    xyz: np.ndarray,
    seeds: np.ndarray,
    uniform: np.ndarray,
    count: int,
    radius: int,
    cols: int,
    normals: np.ndarray,
    d: np.ndarray,
) -> bool: ...
def admit(
    normals: np.ndarray,
    d: np.ndarray,
    min_d: Real,
    max_d: Real,
    max_abs_c: Real,
    check_c: bool,
    tan_roll: Real,
    check_roll: bool,
    prior_cos: np.ndarray | None,
    min_cos: Real,
) -> tuple[np.ndarray, np.ndarray]: ...
def top_rows(
    g: np.ndarray, d: np.ndarray, normals: np.ndarray, tolerance: Real, below: Real, rescored: int
) -> tuple[np.ndarray, np.ndarray]: ...
def best_row(g: np.ndarray, d: np.ndarray, tolerance: Real, below: Real) -> int: ...
def centred_inliers(
    near: np.ndarray, distance: np.ndarray, offset: Real, band: Real, inside: np.ndarray
) -> tuple[np.ndarray, tuple[float, float, float] | None]: ...
def probe(points: np.ndarray, uniform: np.ndarray) -> np.ndarray: ...
def band_middle(
    near: np.ndarray, distance: np.ndarray, offset: Real, inside: np.ndarray, k: int, limit: float
) -> tuple[float, np.ndarray | None, np.ndarray | None]: ...
def measure(
    xyz: np.ndarray, distance: np.ndarray, offset: Real, tolerance: Real, below: Real
) -> tuple[np.ndarray, np.ndarray, int, int]: ...
def occupied_cells(scaled: np.ndarray) -> int: ...
def under_voters(
    height: np.ndarray, offset: Real, below: Real, valid: np.ndarray, xyz: np.ndarray, out: np.ndarray
) -> np.ndarray: ...
