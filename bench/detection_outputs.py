"""Record, or compare against a recording, the detector's ``--json`` output on every real frame.

A change that must not change answers (a faster kernel, a refactoring) is checked with it:

    python bench/detection_outputs.py record /tmp/before.jsonl   # on the commit before the change
    python bench/detection_outputs.py compare /tmp/before.jsonl  # after it: byte-identical or not

Every real depth frame of ``../shared/data`` (the catalogue's scenes without the rendered
Redwood frames, the uc3m and skeltrack frames) and the two test fixtures run through both
pipelines (``default``, ``paper``), each with no floor and with a fixed sensor pose (0.8 m,
pitch 5 deg, roll 2 deg: any plane exercises floor removal and the floor-normal extents).
Each line is ``{"frame", "pipeline", "floor", "result"}`` where ``result`` is the text
``fcm-people detect --json`` prints, without its ``timings`` (which are not reproducible).
``compare`` prints the first differing lines and exits 1 when anything differs.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from service.core.frame import FloorPlane, Frame, Intrinsics  # noqa: E402
from service.core.io import frame_from_files, frame_from_pcd  # noqa: E402
from service.core.loading import MODES, load_detector  # noqa: E402
from service.core.results import detection_to_dict  # noqa: E402
from service.datasets import data_root, depth_scenes, skeltrack_scenes, uc3m_scenes  # noqa: E402

FIXTURES = REPO / "tests" / "fixtures"
POSE = FloorPlane.from_sensor_pose(0.8, 5.0, 2.0)


def frames() -> Iterator[tuple[str, Frame]]:
    """The fixtures, then every real frame of the shared data (when it is there)."""
    yield "fixture:person.pcd", frame_from_pcd(FIXTURES / "person.pcd")
    yield (
        "fixture:office1",
        frame_from_files(
            FIXTURES / "office1_depth_mm.png",
            FIXTURES / "office1_rgb.png",
            intrinsics=Intrinsics(525.0, 525.0, 320.0, 240.0),
        ),
    )
    try:
        root = data_root()
    except FileNotFoundError:
        return
    scenes = [s for s in depth_scenes(root) if not s.synthetic] + uc3m_scenes(root) + skeltrack_scenes(root)
    for scene in scenes:
        yield scene.name, scene.load()


def records() -> Iterator[str]:
    detectors = {mode: load_detector(mode=mode) for mode in MODES}
    for name, frame in frames():
        for floor_name, floor in (("none", None), ("pose", POSE)):
            posed = replace(frame, floor=floor)
            for mode, detector in detectors.items():
                result = detection_to_dict(detector.detect(posed))
                del result["timings"]
                yield json.dumps(
                    {"frame": name, "pipeline": mode, "floor": floor_name, "result": json.dumps(result)}
                )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("action", choices=["record", "compare"])
    parser.add_argument("path", type=Path, help="the recording (JSON lines)")
    args = parser.parse_args(argv)
    if args.action == "record":
        with open(args.path, "w", encoding="utf-8") as out:
            n = 0
            for line in records():
                out.write(line + "\n")
                n += 1
        print(f"recorded {n} outputs to {args.path}")
        return 0
    old = {}
    for line in args.path.read_text(encoding="utf-8").splitlines():
        entry = json.loads(line)
        old[(entry["frame"], entry["pipeline"], entry["floor"])] = entry["result"]
    seen, differing = 0, []
    for line in records():
        entry = json.loads(line)
        key = (entry["frame"], entry["pipeline"], entry["floor"])
        seen += 1
        if old.pop(key, None) != entry["result"]:
            differing.append(key)
    for key in differing[:20]:
        print("differs:", *key)
    for key in list(old)[:20]:
        print("missing now:", *key)
    print(f"{seen} outputs compared: {len(differing)} differ, {len(old)} recorded but not produced")
    return 1 if differing or old else 0


if __name__ == "__main__":
    raise SystemExit(main())
