# Types of the compiled colour-table gather (_colour.pyx), for mypy.
import numpy as np

KERNEL_VERSION: int

def gather_masked_rows(
    colour: np.ndarray,
    mask: np.ndarray,
    table: np.ndarray,
    levels: int,
    shift: int,
    position: int,
    rows: np.ndarray,
) -> tuple[int, int]: ...
def gather_pixel_rows(
    pixels: np.ndarray, table: np.ndarray, levels: int, shift: int, start: int, rows: np.ndarray
) -> int: ...
