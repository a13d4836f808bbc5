"""Target profiles: learn a person's clothes from a few examples while the service runs.

A *target* is a named colour model (fuzzy colour histogram §4.1 + FCM §5.1, c = 2, m = 2,
threshold 0.65 by default) stored as ``<state>/targets/<name>.json`` (the state directory): a ``fcm-people/
target-model`` file (:mod:`service.core.models`, versioned JSON) whose ``provenance`` records
every example it was learned from (frame id, how the domain was chosen, pixel counts, its
human membership), the negative counts by source, the training method and the date.

Enrolment (:func:`enrol`)
-------------------------
An *example* is a frame with colour plus either a mask (nonzero pixels mark the person) or the
id of a domain (as ``/v1/detect`` numbers them for that frame).

- **Which pixels.**  The frame is run through the detector; the example's domain is the gated
  domain (size-gated, §2.1) that overlaps the mask most (ties: the lower id), and its
  histogram is taken over *all* the domain's pixels: exactly the pixels detection will
  histogram when it meets the person again.  The mask only chooses the domain, so a rough
  mask (a box, a scribble) works and background inside it does not leak into the colours.
  A mask overlapping no gated domain is refused.
- **Negatives.**  Negative examples, when given, are used alone.  Otherwise the negatives are
  the other domains judged human in the positive frames plus the shipped generic negatives
  (``models/generic_negatives.json``: PennFudan pedestrians, see
  :func:`build_generic_negatives`).
- **Training** (:func:`train_target`): FCM with c = 2 seeded by the paper's initial memberships
  (§5.1: own class 0.8-1.0, the other 0-0.2), m = 2, one eq 7 update with the two classes
  balanced (each class carries half the total weight); see the measurement there.

Enrolment by reference (:func:`enrol_by_reference`)
---------------------------------------------------
An example may also be a *reference* ``(robot, frame_id, domain_id)`` to a domain of a frame
the service detected recently (over Zenoh from ``robot``, or over HTTP as robot ``"http"``
when the detection was given a frame id): its histogram comes from what detection kept of the
frame (:class:`service.recent.RecentFrames`), so nothing is uploaded or detected again.  Only
human domains can be referred to; the default negatives are as above.

The running set (:class:`TargetRegistry`)
----------------------------------------
Enrolments and deletions are serialised by a lock.  Each builds a *new*
:class:`~service.core.detector.Detector` (``with_targets``: shape model and colour table
shared), writes or removes the profile file atomically, and only then publishes the new
detector (:attr:`TargetRegistry.detector`, the one reference the HTTP routes and the front
ends read per frame; listeners, such as the detection processes, are then called).  A
detection that started before the swap finishes with the old detector; the next one sees the
new target.  Any failure before the swap leaves the previous profile and detector in place.

The modules, one job each: :mod:`~service.targets.negatives` (the generic negatives),
:mod:`~service.targets.enrolment` (enrolment from uploaded examples and the training),
:mod:`~service.targets.references` (enrolment by reference), :mod:`~service.targets.payloads`
(the Zenoh enrolment payload, mask images) and :mod:`~service.targets.registry` (the running set).

Rebuild the generic negatives::

    python -m service.targets build-negatives [--data ../shared/data] [--out models/generic_negatives.json]
"""


from service.targets.enrolment import (
    DEFAULT_THRESHOLD,
    MAX_EXAMPLES,
    EnrolmentError,
    EnrolmentResult,
    Example,
    check_name,
    enrol,
    train_parts,
    train_target,
)
from service.targets.negatives import (
    GENERIC_NEGATIVES_FORMAT,
    GenericNegatives,
    build_generic_negatives,
    generic_for,
    load_generic_negatives,
    pennfudan_person_parts,
    pennfudan_person_pixels,
    shipped_generic_negatives,
)
from service.targets.payloads import decode_enrolment, decode_mask
from service.targets.references import FrameRef, enrol_by_reference, parse_reference_body, parse_references
from service.targets.registry import (
    FixedDetector,
    TargetRegistry,
    enrolment_to_dict,
    profile_summary,
    target_info,
)

__all__ = [
    "DEFAULT_THRESHOLD",
    "GENERIC_NEGATIVES_FORMAT",
    "MAX_EXAMPLES",
    "EnrolmentError",
    "EnrolmentResult",
    "Example",
    "FixedDetector",
    "FrameRef",
    "GenericNegatives",
    "TargetRegistry",
    "build_generic_negatives",
    "check_name",
    "decode_enrolment",
    "decode_mask",
    "enrol",
    "enrol_by_reference",
    "enrolment_to_dict",
    "generic_for",
    "load_generic_negatives",
    "parse_reference_body",
    "parse_references",
    "pennfudan_person_parts",
    "pennfudan_person_pixels",
    "profile_summary",
    "shipped_generic_negatives",
    "target_info",
    "train_parts",
    "train_target",
]
