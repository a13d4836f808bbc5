"""A stand-in for the ``eclipse/zenoh`` router image, for tests on machines that cannot pull it.

A Python session in router mode routes between client and peer sessions, which is all the tests
need (no REST plugin, no storages).  Listens on tcp/[::]:7447 like zenohd; ``-l``/``-e`` add
endpoints.  Runs until SIGTERM or SIGINT, then closes the session (zenoh hangs at exit otherwise).
"""

from __future__ import annotations

import argparse
import json
import signal
import threading

import zenoh


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("-l", "--listen", action="append", default=None)
    parser.add_argument("-e", "--connect", action="append", default=[])
    args = parser.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps(args.listen or ["tcp/[::]:7447"]))
    if args.connect:
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    with zenoh.open(conf) as session:
        print(
            f"zenoh router stand-in {session.zid()} listening on {args.listen or ['tcp/[::]:7447']}",
            flush=True,
        )
        stop.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
