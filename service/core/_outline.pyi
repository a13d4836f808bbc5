# Types of the compiled outline kernels (_outline.pyx), for mypy.
import numpy as np

KERNEL_VERSION: int

def area_resize(
    image: np.ndarray, inv_scale_x: float, inv_scale_y: float, level: int, out: np.ndarray
) -> bool: ...
def label_upper_pass(
    labels: np.ndarray,
    height: np.ndarray,
    label: int,
    threshold: float,
    level: int,
    mask: np.ndarray,
    upper: np.ndarray,
) -> tuple[int, int, int, int]: ...
def mask_upper_pass(
    mask: np.ndarray, height: np.ndarray, threshold: float, level: int, upper: np.ndarray
) -> tuple[int, int, int, int]: ...
def dilated_outline(image: np.ndarray, threshold: int, size: int) -> tuple[int, np.ndarray | None]: ...
def mask_outline(
    mask: np.ndarray, every_point: bool, dx: int = ..., dy: int = ...
) -> tuple[int, np.ndarray | None]: ...
