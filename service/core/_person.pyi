# Types of the compiled person-candidate and person-check kernels (_person.pyx), for mypy.
import numpy as np

KERNEL_VERSION: int

# (head_depth_m, head_low_m, head_high_m, shoulder_drop_m, shoulder_width_m, min_gap_m, peak_m)
Rule = tuple[float, float, float, float, float, float, float]

def top_profile(
    labels: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    ku: np.ndarray,
    kv: np.ndarray,
    axis: np.ndarray,
    label: int,
    x0: int,
    y0: int,
    x1: int,
    y1: int,
    top: np.ndarray,
    across: np.ndarray,
) -> int: ...
def head_columns(top: np.ndarray, across: np.ndarray, rule: Rule, max_heads: int) -> list[int]: ...
def split_cuts(
    labels: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    ku: np.ndarray,
    kv: np.ndarray,
    axis: np.ndarray,
    domains: np.ndarray,
    boxes: np.ndarray,
    rule: Rule,
    max_heads: int,
    valley_drop_m: float,
) -> list[list[int]]: ...
def label_closing(
    labels: np.ndarray, label: int, x0: int, y0: int, x1: int, y1: int, size: int
) -> tuple[int, int]: ...
def mask_closing(mask: np.ndarray, size: int) -> tuple[int, int]: ...
def hidden_below(
    labels: np.ndarray,
    depth: np.ndarray,
    label: int,
    x0: int,
    y0: int,
    x1: int,
    y1: int,
    steps: int,
    nearer_mm: float,
    share: float,
) -> bool: ...
def check_domains(
    labels: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    ku: np.ndarray,
    kv: np.ndarray,
    axis: np.ndarray,
    candidates: np.ndarray,
    domain: np.ndarray,
    box: np.ndarray,
    height_min: np.ndarray,
    support_mm: float,
    view_limit: int,
    min_solidity: float,
    closing_px: int,
    check_head: bool,
    rule: Rule,
    hidden_px: int,
    hidden_mm: float,
    hidden_share: float,
) -> np.ndarray: ...
def head_sized(
    pixel_count: np.ndarray,
    box: np.ndarray,
    height_min: np.ndarray,
    height_max: np.ndarray,
    width_min: np.ndarray,
    width_max: np.ndarray,
    min_pixels: int,
    height_low: float,
    height_high: float,
    width_low: float,
    width_high: float,
) -> np.ndarray: ...
def split_candidates(
    pixel_count: np.ndarray,
    box: np.ndarray,
    height_min: np.ndarray,
    height_max: np.ndarray,
    width_min: np.ndarray,
    width_max: np.ndarray,
    point_sum: np.ndarray,
    fx: float,
    fy: float,
    min_pixels: int,
    min_area_m2: float,
    min_height_m: float,
    max_height_m: float,
    min_width_m: float,
    max_width_m: float,
) -> np.ndarray: ...
def size_gate(
    pixel_count: np.ndarray,
    box: np.ndarray,
    height_min: np.ndarray,
    height_max: np.ndarray,
    width_min: np.ndarray,
    width_max: np.ndarray,
    view_x0: int,
    view_y0: int,
    view_x1: int,
    view_y1: int,
    margin: int,
    min_pixels: int,
    min_height_m: float,
    min_height_cut_m: float,
    max_height_m: float,
    min_width_m: float,
    min_width_cut_m: float,
    max_width_m: float,
) -> np.ndarray: ...
def head_contacts(
    labels: np.ndarray,
    depth: np.ndarray,
    head: int,
    x0: int,
    y0: int,
    x1: int,
    y1: int,
    gap_px: int,
    step_mm: float,
) -> tuple[int, int, int]: ...
def relabel(labels: np.ndarray, source: int, target: int, x0: int, y0: int, x1: int, y1: int) -> int: ...
def merge_into(
    pixel_count: np.ndarray,
    box: np.ndarray,
    height_min: np.ndarray,
    height_max: np.ndarray,
    width_min: np.ndarray,
    width_max: np.ndarray,
    point_sum: np.ndarray,
    source: int,
    target: int,
) -> None: ...
def depth_spread(
    labels: np.ndarray,
    depth: np.ndarray,
    ku: np.ndarray,
    kv: np.ndarray,
    along_x: float,
    along_y: float,
    along_z: float,
    label: int,
    x0: int,
    y0: int,
    x1: int,
    y1: int,
    step: int,
) -> tuple[float, float, int]: ...
