# Types of the compiled resampling kernel (_fourier.pyx), for mypy.
import numpy as np

KERNEL_VERSION: int

def resample(
    points: np.ndarray,
    closed: bool,
    step: float,
    n_segments: int,
    x_out: np.ndarray | None = ...,
    y_out: np.ndarray | None = ...,
) -> tuple[np.ndarray, np.ndarray] | None: ...
