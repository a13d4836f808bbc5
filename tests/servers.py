"""Real servers for tests: uvicorn on a free loopback port, in a thread or in a subprocess.

In a thread (fast; the app is built in the test process)::

    with ThreadServer(create_app(Settings(zenoh_enabled=False))) as server:
        httpx.get(server.url + "/healthz")

As the real command (``fcm-people serve``, in its own process; stops it with SIGINT)::

    with ServeProcess(["--no-zenoh"]) as server:
        httpx.get(server.url + "/readyz")

The thread server binds its socket itself (port 0, so no race for the port) and hands it to uvicorn;
the subprocess gets a port that was free a moment before.  Both wait until the app has finished
its lifespan start-up and raise with the server's own error when it fails to start.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import httpx
import uvicorn

__all__ = [
    "NO_SCOUTING",
    "ServeProcess",
    "ThreadServer",
    "copy_models",
    "free_port",
    "front_options",
    "run_cli",
    "zenoh_config_file",
]

REPO = Path(__file__).resolve().parents[1]
HOST = "127.0.0.1"
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}


def copy_models(folder: Path) -> Path:
    """A writable copy of the shipped models (``models/*.json``) in ``folder/models``: tests that
    enrol targets write their profiles there, never into the repository."""
    models = folder / "models"
    models.mkdir(parents=True, exist_ok=True)
    for path in (REPO / "models").glob("*.json"):
        shutil.copy(path, models / path.name)
    return models


def zenoh_config_file(folder: Path) -> Path:
    """A zenoh JSON5 configuration with multicast and gossip scouting off (tests connect to
    explicit loopback endpoints, and must not find other sessions on the machine)."""
    path = folder / "zenoh.json5"
    path.write_text(json.dumps({"scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
    return path


def peer_settings(models_dir: Path, endpoint: str, folder: Path, **overrides: Any) -> Any:
    """``Settings`` of a service with its models in ``models_dir`` (also its state directory: the
    enrolled targets are ``models_dir/targets/``), in Zenoh peer mode listening
    on ``endpoint`` without scouting (its configuration file written to ``folder``), with two
    detection threads and 8 frames kept for enrolment by reference; ``overrides`` win."""
    from service.settings import Settings

    fields: dict[str, Any] = {
        "models_dir": models_dir,
        "state_dir": models_dir,
        "workers": 2,
        "zenoh_mode": "peer",
        "zenoh_listen": [endpoint],
        "zenoh_config": zenoh_config_file(folder),
        "enrol_cache_frames": 8,
    }
    return Settings(**{**fields, **overrides})


def front_options(endpoint: str, *, mode: str = "peer", **settings: Any) -> Any:
    """``ZenohOptions`` of a Zenoh front end built in a test, from ``Settings`` as the service's
    are: a peer listening on ``endpoint`` (``mode="client"``: a client connecting to it), scouting
    off; ``settings`` are other ``Settings`` fields (``workers=2``, ``floor_tracking=False``)."""
    from service.settings import Settings
    from service.zenoh_front import ZenohOptions

    where = {"zenoh_connect": [endpoint]} if mode == "client" else {"zenoh_listen": [endpoint]}
    return ZenohOptions.from_settings(
        Settings(zenoh_mode=mode, **where, **settings), config_overrides=NO_SCOUTING
    )


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """``fcm-people ARGS...`` as a subprocess (``python -m service.cli``), its output captured."""
    return subprocess.run(
        [sys.executable, "-m", "service.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


def free_port(host: str = HOST) -> int:
    """A TCP port that was free on ``host`` when this returned."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


class ThreadServer:
    """uvicorn serving ``app`` on 127.0.0.1 in a daemon thread; a context manager.

    ``port`` 0 (default) takes a free port; a given one (a restart on the same address) is
    bound with ``SO_REUSEADDR``."""

    def __init__(self, app: Any, *, start_timeout: float = 60.0, port: int = 0, **config: Any) -> None:
        self.app = app
        self.start_timeout = start_timeout
        self.config = {"log_level": "warning", "lifespan": "on", "log_config": None, **config}
        self.server: uvicorn.Server | None = None
        self.port = port
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self.error: BaseException | None = None

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}"

    def __enter__(self) -> ThreadServer:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((HOST, self.port))
        self._sock, self.port = sock, int(sock.getsockname()[1])
        self.server = uvicorn.Server(uvicorn.Config(self.app, **self.config))
        self._thread = threading.Thread(target=self._run, args=(sock,), name="uvicorn", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + self.start_timeout
        while not self.server.started:
            if not self._thread.is_alive():
                self.__exit__(None, None, None)
                raise RuntimeError(f"uvicorn did not start ({self.error!r}; see the log above)")
            if time.monotonic() > deadline:
                self.__exit__(None, None, None)
                raise TimeoutError(f"uvicorn did not start within {self.start_timeout} s")
            time.sleep(0.01)
        return self

    def _run(self, sock: socket.socket) -> None:
        assert self.server is not None
        try:
            self.server.run(sockets=[sock])
        except BaseException as exc:  # uvicorn exits with SystemExit(3) when the lifespan fails
            self.error = exc

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.server is not None:
            self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=15)
            if self._thread.is_alive():
                raise RuntimeError("uvicorn thread did not stop within 15 s")
        if self._sock is not None:
            self._sock.close()


class ServeProcess:
    """``python -m service.cli serve --host 127.0.0.1 --port P *args`` in a subprocess.

    Waits for ``/readyz`` (``wait="readyz"``, default) or ``/healthz``; on exit sends SIGINT and
    waits ``stop_timeout`` seconds, then kills.  ``returncode`` and ``output`` (stdout + stderr)
    are kept for assertions.
    """

    def __init__(
        self,
        args: Sequence[str] = (),
        *,
        env: dict[str, str] | None = None,
        wait: str = "readyz",
        start_timeout: float = 60.0,
        stop_timeout: float = 15.0,
    ) -> None:
        self.port = free_port()
        self.args = [sys.executable, "-m", "service.cli", "serve", "--host", HOST, "--port", str(self.port)]
        self.args += list(args)
        self.env = {**os.environ, **(env or {})}
        self.wait = wait
        self.start_timeout = start_timeout
        self.stop_timeout = stop_timeout
        self.returncode: int | None = None
        self.output = ""
        self._proc: subprocess.Popen[bytes] | None = None
        self._log = tempfile.TemporaryFile()

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}"

    def __enter__(self) -> ServeProcess:
        self._proc = subprocess.Popen(
            self.args, cwd=REPO, env=self.env, stdout=self._log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + self.start_timeout
        while True:
            if self._proc.poll() is not None:
                self._finish()
                raise RuntimeError(f"fcm-people serve exited with {self.returncode}:\n{self.output}")
            try:
                if httpx.get(f"{self.url}/{self.wait}", timeout=1.0).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.__exit__(None, None, None)
                raise TimeoutError(
                    f"fcm-people serve not ready within {self.start_timeout} s:\n{self.output}"
                )
            time.sleep(0.05)

    def stop(self) -> int:
        """SIGINT, wait, kill if needed; returns the exit status."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.send_signal(signal.SIGINT)
            try:
                self._proc.wait(timeout=self.stop_timeout)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        return self._finish()

    def _finish(self) -> int:
        assert self._proc is not None
        self.returncode = self._proc.returncode
        self._log.seek(0)
        self.output = self._log.read().decode("utf-8", "replace")
        return int(self.returncode if self.returncode is not None else -1)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()
        self._log.close()
