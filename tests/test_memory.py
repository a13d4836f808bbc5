"""service.memory: the service keeps its freed heap (glibc) unless the operator says otherwise, and
an app that owns its process freezes its start-up objects once loaded (and one among others
does not)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

CALL = "from service.memory import keep_freed_heap; print(keep_freed_heap())"


def run(env: dict[str, str]) -> str:
    done = subprocess.run([sys.executable, "-c", CALL], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt(M_TOP_PAD) is glibc's")
def test_sets_the_pad_with_glibc() -> None:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TOP_PAD_"}
    assert run(env) == "True"


@pytest.mark.parametrize(
    "setting", [("MALLOC_TOP_PAD_", "1048576"), ("GLIBC_TUNABLES", "glibc.malloc.top_pad=1048576")]
)
def test_an_operators_own_pad_wins(setting: tuple[str, str]) -> None:
    assert run({**os.environ, setting[0]: setting[1]}) == "False"


LIFESPAN = """
import asyncio, gc
from service.app import create_app
from service.settings import Settings

app = create_app(Settings(zenoh_enabled=False), owns_process={owns})
async def main():
    before = gc.get_freeze_count()
    async with app.router.lifespan_context(app):
        print(before, gc.get_freeze_count())
asyncio.run(main())
"""


@pytest.mark.parametrize("owns", [True, False])
def test_an_app_that_owns_its_process_freezes_the_start_up_objects(owns: bool) -> None:
    done = subprocess.run(
        [sys.executable, "-c", LIFESPAN.format(owns=owns)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    before, after = (int(n) for n in done.stdout.split())
    assert before == 0
    assert (after > 10_000) if owns else (after == 0)  # the loaded service: tens of thousands
