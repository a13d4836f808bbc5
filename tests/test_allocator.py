"""service.allocator: the service keeps its freed heap (glibc), unless the operator says otherwise."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

CALL = "from service.allocator import keep_freed_heap; print(keep_freed_heap())"


def run(env: dict[str, str]) -> str:
    done = subprocess.run([sys.executable, "-c", CALL], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt(M_TOP_PAD) is glibc's")
def test_sets_the_pad_with_glibc() -> None:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TOP_PAD_"}
    assert run(env) == "True"


def test_an_operators_malloc_top_pad_wins() -> None:
    assert run({**os.environ, "MALLOC_TOP_PAD_": "1048576"}) == "False"
