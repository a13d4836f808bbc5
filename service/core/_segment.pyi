# Types of the compiled segmentation kernel (_segment.pyx), for mypy.
import numpy as np

KERNEL_VERSION: int

def segment(
    depth: np.ndarray,
    ku: np.ndarray,
    kv: np.ndarray,
    row_scale: np.ndarray,
    column_scale: np.ndarray,
    up: np.ndarray,
    across: np.ndarray,
    has_floor: bool,
    floor_tolerance_mm: float,
    max_depth_mm: int,
    limit: float,
    labels: np.ndarray,
    height: np.ndarray,
) -> tuple[int, tuple[int, int, int, int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
