"""The Zenoh front end: robots publish frames, the service publishes results.

Key expressions (``<prefix>`` is the settings' robot key prefix, ``fcm`` by default; it may
have several chunks, e.g. ``site1/fcm``; ``<robot>`` is exactly one chunk):

================================  ==========================  ===================================
key                               who                         payload
================================  ==========================  ===================================
``<prefix>/<robot>/frame``        robot puts, service subs    wire frame (``client.wire``)
``<prefix>/<robot>/detections``   service puts (BLOCK)        JSON result, or the error payload
``<prefix>/<robot>/detect``       service queryable           query: wire frame; reply: JSON
                                                              result, or ``reply_err`` + error
``<prefix>/targets/<name>/enrol``  service queryable          query: enrolment payload
                                                              (``client.enrolment.encode_enrolment``:
                                                              ``FCME`` header + wire frames +
                                                              masks), or by reference a JSON
                                                              object (first non-blank byte
                                                              ``{``), as ``POST /v1/targets``;
                                                              reply: JSON enrolment, or
                                                              ``reply_err`` + error
``<prefix>/targets/<name>/delete`` service queryable          no payload; reply ``{"deleted"}``
``<prefix>/targets``               service queryable          no payload; reply ``{"targets":
                                                              [...]}``, as ``GET /v1/targets``
================================  ==========================  ===================================

One subscriber on ``<prefix>/*/frame`` serves every robot, one queryable on
``<prefix>/*/detect`` answers request/reply and one on ``<prefix>/targets/**`` lists, enrols
and deletes targets (when the front end is given a ``TargetRegistry``).  An enrolment payload is
limited to ``max_frame_bytes`` in all, as an HTTP body is; its frames go through the same
checks as ``/v1/detect``'s.  By reference, the payload is ``{"examples": [{"robot", "frame_id",
"domain_id"}, ...], "negatives": [...], "threshold": t}`` naming domains of frames the service
detected recently: every frame with a frame id that comes in on ``<prefix>/<robot>/frame`` or
``.../detect`` is kept under ``<robot>`` (``service.recent``; robot ``http`` holds the HTTP
detections).  The front end reads the registry's current detector once per frame: the frame
after an enrolment is detected with the new target set.

Concurrency
-----------
Zenoh calls the subscriber and queryable callbacks on its own threads; they only copy the
payload out (a ``memcpy`` of about 1 MB) and hand it over, never decode or detect.

- **Frames** go to :class:`LatestFrameSlots`: one slot per robot holding only its newest
  *undecoded* frame.  A frame arriving while its robot's slot is still full overwrites it and
  the older one is counted as dropped (latest frame wins).  A fixed pool of worker threads
  takes robots in arrival order (round robin, fair between robots); a robot is processed by
  one worker at a time, so its results come out in order.  A robot's slot is freed as soon as
  it has nothing pending or in flight, and at most ``max_robots`` robots hold a slot at once:
  a frame from one more robot is refused with a counted ``too_many_robots`` error.  Memory is
  therefore bounded by ``(max_robots + workers) * max_frame_bytes``.
- **Queries** go to a bounded queue served by their own small pool; when it is full the query
  is answered at once with ``reply_err`` code ``busy``.

Errors never stop the service: a malformed frame (bad wire bytes, an invalid frame, a
detector ``FrameError``) gets the error payload ``{"error": {"code", "message"}, "frame_id"}``
published on the robot's detections key (or as ``reply_err``) and is counted with its reason;
an unexpected exception is logged with its traceback and counted as ``internal``.  Error
codes (also the metrics' ``reason``), shared with HTTP where they mean the same:
``bad_frame`` (undecodable wire bytes or an invalid frame), ``payload_too_large``,
``bad_request`` (a query without payload, or on a wildcard key), ``busy`` (query backlog
full), ``too_many_robots``, ``not_ready`` (shutting down) and ``internal``; enrolment adds
``bad_name``, ``bad_example`` (empty mask, no such domain, not a human domain, no colour),
``unknown_frame`` (a reference to a frame that is not, or no longer, among the recent ones),
``not_found`` and ``conflict``; the API token (:mod:`service.auth`) adds ``unauthorized`` (no
token in the query's attachment) and ``forbidden`` (a wrong one, or none configured on a session
reachable beyond this machine).

Notes
-----
- Results are published with congestion control BLOCK: they are small and rare (at most one
  per processed frame) and a dropped result leaves the robot waiting for nothing.  A blocked
  put is bounded by zenoh's ``wait_before_close`` (5 s by default), after which the link is
  closed, so a stuck subscriber cannot hold a worker forever.
- eclipse-zenoh 1.x hangs at interpreter exit while a callback subscriber or queryable is
  declared on an open session: :meth:`ZenohFront.close` must run (the FastAPI lifespan, or
  ``with ZenohFront(...)``).  It is idempotent and bounded by its ``timeout``.
- Open the session (``start``) in the process that serves it: never fork after opening.

Modules: :mod:`~service.zenoh_front.front` (session, subscriber, frame workers, the detect
queryable), :mod:`~service.zenoh_front.slots` (the latest-frame-wins slots),
:mod:`~service.zenoh_front.target_queries` (the targets queryable),
:mod:`~service.zenoh_front.options` and :mod:`~service.zenoh_front.replies`.
"""

from __future__ import annotations

from client.zenoh_sender import zenoh_config

from .front import FrontStats, ZenohFront
from .options import ZenohOptions
from .slots import LatestFrameSlots, Offer

__all__ = ["FrontStats", "LatestFrameSlots", "Offer", "ZenohFront", "ZenohOptions", "zenoh_config"]
