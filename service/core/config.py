"""Every parameter of the pipeline in one place, with the paper's values as defaults.

``DetectorConfig.paper()`` is the method exactly as written in the paper (with its printing
errors fixed, see ``fcm.py``); ``DetectorConfig()`` is the project's default, which differs
only where a variant measured better on real data (each difference is listed, with its
measurement, in the field's comment and in the README's "Quality" section).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

__all__ = ["ContourKind", "DetectorConfig"]

ContourKind = Literal["open", "closed"]


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of segmentation, gating, shape features and the two classifiers."""

    # §2.1 segmentation: 4-neighbours closer than this in 3D share a label.
    neighbour_distance_mm: float = 50.0
    # §2.1 floor removal: points less than this above the floor plane are dropped.  The paper
    # gives no value; 50 mm matches the labelling distance and Kinect noise at 3 m.
    floor_tolerance_mm: float = 50.0
    # Depth readings beyond this are ignored (Kinect v2 range is 0.5-8 m, §6.1).
    max_depth_mm: int = 8000
    # The floor found in the frame (``floor_fit.py``): fitted when the frame gives none, refined
    # near the given one otherwise.  The paper knows its sensor's height and fits nothing.
    fit_floor: bool = True
    # Person candidates (``candidates.py``), between the labelling and the gate: a head cut from
    # its torso by the 50 mm rule is rejoined (head-sized domain: height and width ranges in m,
    # pixels, fill; resting on the torso within ``rejoin_gap_px`` rows and ``rejoin_step_mm`` of
    # depth, over ``rejoin_min_contact`` of its columns) ...
    rejoin_heads: bool = True
    rejoin_head_height_m: tuple[float, float] = (0.10, 0.40)
    rejoin_head_width_m: tuple[float, float] = (0.10, 0.35)
    rejoin_min_pixels: int = 150
    rejoin_gap_px: int = 6
    rejoin_step_mm: float = 300.0
    rejoin_min_contact: float = 0.3
    # ... and a domain with two or more heads on its top profile is cut between them (domain
    # width range; heads with a valley ``split_valley_drop_m`` deep between them; only domains
    # covering two people's head and shoulders, ``split_min_person_area_m2`` each).
    split_people: bool = True
    split_min_width_m: float = 0.5
    split_max_width_m: float = 3.0
    split_valley_drop_m: float = 0.15
    split_min_person_area_m2: float = 0.25
    split_max_people: int = 6
    # A head on a top profile (``heads.py``): ``head_width_m`` wide ``head_depth_m`` below its
    # top, ``shoulder_width_m`` wide ``shoulder_drop_m`` below it, the highest point within
    # ``head_peak_m``; heads ``head_min_gap_m`` apart.
    head_depth_m: float = 0.12
    head_width_m: tuple[float, float] = (0.08, 0.26)
    shoulder_drop_m: float = 0.45
    shoulder_width_m: float = 0.3
    head_min_gap_m: float = 0.3
    head_peak_m: float = 0.1
    # §2.1 size gating, metres: extent along the up direction and across it.
    min_height_m: float = 0.5
    max_height_m: float = 1.9
    # Default 0.2 m: a person seen side-on is 0.2-0.3 m deep (the uc3m side views measure
    # 0.31-0.36 m with arms, UvA's profile 0.26 m); the paper's 0.3 m is DetectorConfig.paper().
    min_width_m: float = 0.2
    max_width_m: float = 1.5
    # Domains with fewer pixels are never gated in: they carry no usable contour.
    min_pixels: int = 100
    # Checks of a person after the size gate (``person_checks.py``): a solid surface (pixels over
    # those of the closing by a ``check_closing_px`` square at least ``check_solidity``), standing
    # on something (with a floor: lowest point at most ``check_support_m`` above it, unless cut by
    # the view or hidden below: a pixel within ``check_hidden_px`` rows ``check_hidden_mm`` nearer
    # under ``check_hidden_share`` of its lowest pixels) and a head; None / False: no check.
    check_solidity: float | None = 0.95
    check_closing_px: int = 7
    check_support_m: float | None = 0.7
    check_hidden_px: int = 8
    check_hidden_mm: float = 150.0
    check_hidden_share: float = 0.3
    check_head: bool = True
    # ... and not too deep for a person (``person_checks.depth_ratio``): the domain's extent along
    # the horizontal viewing direction (5th to 95th percentile of its points, m) over its height
    # (along the floor normal; -y without a floor) at most ``check_depth_ratio[0]``, or ``[1]``
    # for a domain the view cuts at the bottom (taller than what is seen); a person's body is
    # less than half as deep as it is tall, a chair, a table top or a shelf about as deep as
    # tall.  None: no check.
    check_depth_ratio: tuple[float, float] | None = (0.45, 0.85)
    # A domain cut by the image border (within ``border_px``) is larger than what is seen, so
    # its minimum height (cut at the top or bottom) or width (cut at a side) is relaxed to
    # these; None keeps the paper's gate for every domain.  (Paper Fig. 9(c), §6.3: a person
    # at the edge of the view or close to the camera shows only head and shoulders.)
    min_height_when_cut_m: float | None = 0.2
    min_width_when_cut_m: float | None = 0.15
    border_px: int = 3
    # Before the outline is taken, the domain is resized so that its upper half spans this many
    # pixel rows (0: keep the camera's pixels, as the paper does).  The dilation and the pixel
    # staircase then act alike on near and far, small and large domains.
    normalised_rows: int = 64
    # §2.2, §5.2 upper half, dilated by a square structuring element of this side (pixels).
    dilation_px: int = 5
    # Which outline of the upper half feeds the descriptors: the closed boundary, or the
    # open outline from one end of the cut, over the top, to the other end.
    contour: ContourKind = "closed"
    # §2.2 P-type Fourier descriptors: order N (4N real features) and the resampling.  The
    # paper resamples with segment length delta = 0.1 px; ``resample_points`` > 0 uses a fixed
    # number of equal segments instead.
    fourier_order: int = 20
    resample_step_px: float = 0.1
    resample_points: int = 256
    # Each c(k) is divided by |k| ** order_weight_power (0: the paper's plain coefficients).
    # With power 1 the features are, up to a constant, the Fourier coefficients of the curve's
    # position instead of its tangent, so the coarse shape outweighs pixel-level wiggles.
    order_weight_power: float = 1.0
    # §3, §5.1 shape classifier fuzziness and §6.2 decision threshold.
    shape_fuzziness: float = 1.6
    human_threshold: float = 0.51
    # §4.1 fuzzy colour histogram fuzziness, §5.1 target classifier fuzziness and threshold.
    colour_fuzziness: float = 2.0
    target_fuzziness: float = 2.0
    target_threshold: float = 0.65
    # What enrolment learns a target from (detection scores each target by its own model's
    # feature, so profiles of either kind work side by side).  "paper": one fuzzy colour
    # histogram of the whole domain, FCM c = 2 (§4.1, §5.1).  "parts": the histogram and the
    # mean L*a*b* of the upper and of the lower body (``target_parts``: hips and neck as
    # fractions of the person's height above the floor), every example kept as a prototype
    # and eq 8 between the nearest prototype and the nearest other person (service.targets;
    # measured in docs/targets.md).
    target_method: Literal["paper", "parts"] = "parts"
    target_parts: tuple[float, float] = (0.5, 0.85)
    target_lab_weight: float = 3.0

    def __post_init__(self) -> None:
        checks = [
            (self.neighbour_distance_mm > 0, "neighbour_distance_mm must be > 0"),
            (self.floor_tolerance_mm >= 0, "floor_tolerance_mm must be >= 0"),
            (self.max_depth_mm > 0, "max_depth_mm must be > 0"),
            (
                0 < self.rejoin_head_height_m[0] <= self.rejoin_head_height_m[1]
                and 0 < self.rejoin_head_width_m[0] <= self.rejoin_head_width_m[1],
                "need 0 < rejoin_head_height_m[0] <= [1] and 0 < rejoin_head_width_m[0] <= [1]",
            ),
            (
                self.rejoin_min_pixels >= 1 and self.rejoin_gap_px >= 1,
                "rejoin_min_pixels, rejoin_gap_px must be >= 1",
            ),
            (
                self.rejoin_step_mm > 0 and 0 < self.rejoin_min_contact <= 1,
                "need rejoin_step_mm > 0 and rejoin_min_contact in (0, 1]",
            ),
            (
                0 < self.split_min_width_m <= self.split_max_width_m,
                "need 0 < split_min_width_m <= split_max_width_m",
            ),
            (
                self.split_valley_drop_m > 0
                and self.split_min_person_area_m2 > 0
                and self.split_max_people >= 2,
                "need split_valley_drop_m > 0, split_min_person_area_m2 > 0, split_max_people >= 2",
            ),
            (0 < self.head_width_m[0] <= self.head_width_m[1], "need 0 < head_width_m[0] <= [1]"),
            (0 < self.head_depth_m < self.shoulder_drop_m, "need 0 < head_depth_m < shoulder_drop_m"),
            (
                self.shoulder_width_m > 0 and self.head_min_gap_m > 0 and self.head_peak_m > 0,
                "shoulder_width_m, head_min_gap_m and head_peak_m must be > 0",
            ),
            (0 < self.min_height_m <= self.max_height_m, "need 0 < min_height_m <= max_height_m"),
            (0 < self.min_width_m <= self.max_width_m, "need 0 < min_width_m <= max_width_m"),
            (self.min_pixels >= 1, "min_pixels must be >= 1"),
            (
                self.check_solidity is None or 0 < self.check_solidity <= 1,
                "check_solidity must be None or in (0, 1]",
            ),
            (
                self.check_closing_px >= 1 and self.check_hidden_px >= 1,
                "check_closing_px, check_hidden_px must be >= 1",
            ),
            (self.check_support_m is None or self.check_support_m > 0, "check_support_m must be None or > 0"),
            (
                self.check_depth_ratio is None
                or (len(self.check_depth_ratio) == 2 and min(self.check_depth_ratio) > 0),
                "check_depth_ratio must be None or two ratios > 0 (whole, cut at the bottom)",
            ),
            (
                self.check_hidden_mm > 0 and 0 < self.check_hidden_share <= 1,
                "need check_hidden_mm > 0 and check_hidden_share in (0, 1]",
            ),
            (
                self.min_height_when_cut_m is None or self.min_height_when_cut_m > 0,
                "min_height_when_cut_m must be None or > 0",
            ),
            (
                self.min_width_when_cut_m is None or self.min_width_when_cut_m > 0,
                "min_width_when_cut_m must be None or > 0",
            ),
            (self.border_px >= 0, "border_px must be >= 0"),
            (self.dilation_px >= 1, "dilation_px must be >= 1"),
            (self.normalised_rows == 0 or self.normalised_rows >= 16, "normalised_rows must be 0 or >= 16"),
            (self.contour in ("open", "closed"), "contour must be 'open' or 'closed'"),
            (self.fourier_order >= 1, "fourier_order must be >= 1"),
            (self.resample_step_px > 0, "resample_step_px must be > 0"),
            (
                self.resample_points == 0 or self.resample_points > 2 * self.fourier_order,
                "resample_points must be 0 (use resample_step_px) or more than 2 * fourier_order",
            ),
            (self.order_weight_power >= 0, "order_weight_power must be >= 0"),
            (self.shape_fuzziness > 1, "shape_fuzziness (m) must be > 1"),
            (self.colour_fuzziness > 1, "colour_fuzziness (m) must be > 1"),
            (self.target_fuzziness > 1, "target_fuzziness (m) must be > 1"),
            (0 <= self.human_threshold <= 1, "human_threshold must lie in [0, 1]"),
            (0 <= self.target_threshold <= 1, "target_threshold must lie in [0, 1]"),
            (self.target_method in ("paper", "parts"), "target_method must be 'paper' or 'parts'"),
            (
                0 < self.target_parts[0] < self.target_parts[1] <= 1,
                "target_parts must be (lower_top, upper_top) with 0 < lower_top < upper_top <= 1",
            ),
            (self.target_lab_weight >= 0, "target_lab_weight must be >= 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"DetectorConfig: {message}")

    @classmethod
    def paper(cls) -> DetectorConfig:
        """The paper's method as written: closed contour, delta = 0.1 px, the floor as given,
        the 50 mm domains as they are."""
        return cls(
            fit_floor=False,
            rejoin_heads=False,
            split_people=False,
            check_solidity=None,
            check_support_m=None,
            check_head=False,
            check_depth_ratio=None,
            contour="closed",
            normalised_rows=0,
            resample_points=0,
            resample_step_px=0.1,
            order_weight_power=0.0,
            min_height_when_cut_m=None,
            min_width_when_cut_m=None,
            min_width_m=0.3,
            target_method="paper",
        )

    def with_changes(self, **changes: Any) -> DetectorConfig:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
