"""A normal client's detection rate with slow clients connected, against ``fcm-people serve``.

Starts ``fcm-people serve --no-zenoh`` in a subprocess on a free loopback port, then measures a
normal client sending the office1 frame (640x480, depth + colour, 1.5 MB wire frame) closed loop
over one keep-alive connection for ``--seconds``: first alone, then with ``--slow`` clients
connected that each announce the same body (``Content-Length``) and trickle it at ``--rate``
bytes/s, reconnecting at once whenever the service cuts them off.  Prints both rates, their
ratio (the target: >= 0.90), how the normal client's requests were answered, and how the slow
clients were answered.  Figures only; it never asserts.

    python bench/slow_clients.py [--seconds 20] [--slow 20] [--rate 200] [-- serve flags...]

Extra arguments after ``--`` go to ``fcm-people serve`` (for instance ``--max-inflight 2``).
"""

from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from servers import ServeProcess  # noqa: E402

from client.wire import encode_frame  # noqa: E402
from service.core.io import read_color_image, read_depth_image  # noqa: E402

FIXTURES = REPO / "tests" / "fixtures"


def _frame() -> bytes:
    depth = read_depth_image(FIXTURES / "office1_depth_mm.png")
    color = read_color_image(FIXTURES / "office1_rgb.png")
    return encode_frame(depth, intrinsics=(525, 525, 320, 240), color=color, floor_plane=(0, -1, 0, 0.74))


def normal_rate(url: str, body: bytes, seconds: float) -> tuple[float, Counter[int]]:
    statuses: Counter[int] = Counter()
    headers = {"content-type": "application/octet-stream"}
    with httpx.Client(base_url=url, timeout=30.0) as client:
        for _ in range(3):
            client.post("/v1/detect", content=body, headers=headers)
        ok = 0
        start = time.monotonic()
        while time.monotonic() - start < seconds:
            status = client.post("/v1/detect", content=body, headers=headers).status_code
            statuses[status] += 1
            ok += status == 200
        return ok / (time.monotonic() - start), statuses


class SlowClients:
    """``count`` threads, each trickling one body at ``rate`` bytes/s, reconnecting when cut."""

    def __init__(self, port: int, body: bytes, count: int, rate: float) -> None:
        self.port, self.body, self.count, self.rate = port, body, count, rate
        self.answers: Counter[str] = Counter()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._threads = [threading.Thread(target=self._run, daemon=True) for _ in range(count)]

    def __enter__(self) -> SlowClients:
        for thread in self._threads:
            thread.start()
        time.sleep(1.0)  # every slow client connected and trickling
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(5)

    def _count(self, what: str) -> None:
        with self._lock:
            self.answers[what] += 1

    def _run(self) -> None:
        step = max(1, int(self.rate / 10))
        head = (
            "POST /v1/detect HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\n"
            f"Content-Length: {len(self.body)}\r\n\r\n"
        ).encode()
        while not self._stop.is_set():
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=2) as sock:
                    sock.sendall(head)
                    sent = 0
                    sock.setblocking(False)
                    while not self._stop.is_set() and sent < len(self.body):
                        try:
                            answer = sock.recv(4096)
                        except BlockingIOError:
                            answer = None
                        if answer is not None:
                            self._count(answer.split(b" ", 2)[1].decode() if answer else "closed")
                            break
                        sock.sendall(self.body[sent : sent + step])
                        sent += step
                        time.sleep(0.1)
            except OSError as exc:
                self._count(type(exc).__name__)
                time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    args_list = sys.argv[1:] if argv is None else argv
    serve_args: list[str] = []
    if "--" in args_list:
        cut = args_list.index("--")
        args_list, serve_args = args_list[:cut], args_list[cut + 1 :]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--slow", type=int, default=20)
    parser.add_argument("--rate", type=float, default=200.0, help="bytes/s of each slow client")
    args = parser.parse_args(args_list)
    body = _frame()
    with ServeProcess(["--no-zenoh", *serve_args]) as served:
        alone, alone_statuses = normal_rate(served.url, body, args.seconds)
        with SlowClients(served.port, body, args.slow, args.rate) as slow:
            loaded, loaded_statuses = normal_rate(served.url, body, args.seconds)
        answers = dict(slow.answers)
    print(f"normal client alone:              {alone:6.1f} results/s  answers {dict(alone_statuses)}")
    print(
        f"with {args.slow} slow clients ({args.rate:.0f} B/s): {loaded:6.1f} results/s  "
        f"answers {dict(loaded_statuses)}"
    )
    print(f"ratio: {loaded / alone:.3f}   (target >= 0.90)")
    print(f"slow clients were answered: {answers}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
