"""Rebuild the generic negatives: ``python -m service.targets build-negatives``."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import service.targets
from service.core.loading import source_models_dir
from service.targets.negatives import GENERIC_NEGATIVES_FILE, GENERIC_PARTS_FILE, build_generic_negatives


def _write_json_atomic(data: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(json.dumps(data, indent=1) + "\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m service.targets",
        description=service.targets.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser(
        "build-negatives", help="rebuild models/generic_negatives.json from PennFudan"
    )
    build.add_argument("--data", help="data directory (default: $FCM_PEOPLE_DATA or ../shared/data)")
    build.add_argument("--prefix", default="FudanPed", help="image name prefix to take persons from")
    build.add_argument(
        "--method", choices=("paper", "parts"), default="paper", help="the target method's features"
    )
    build.add_argument(
        "--out",
        help=f"file to write (default: the source checkout's models/{GENERIC_NEGATIVES_FILE}, "
        f"parts: {GENERIC_PARTS_FILE})",
    )
    args = parser.parse_args(argv)
    from service.datasets import data_root

    data = data_root(args.data)
    checkout = source_models_dir()
    if args.out is None and checkout is None:
        parser.error("--out is required outside a source checkout (the installed models are read only)")
    default = GENERIC_PARTS_FILE if args.method == "parts" else GENERIC_NEGATIVES_FILE
    out = Path(args.out) if args.out else Path(str(checkout)) / default
    negatives = build_generic_negatives(data, prefix=args.prefix, method=args.method)
    _write_json_atomic(negatives, out)
    print(f"wrote {len(negatives['ids'])} feature vectors to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
