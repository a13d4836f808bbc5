# Types of the compiled contour JSON writer (_results.pyx), for mypy.
import numpy as np

KERNEL_VERSION: int

def points_json(points: np.ndarray) -> str: ...
