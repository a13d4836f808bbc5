"""Shared fixtures.  Tests that need the real data in ``../shared/data`` are marked
``shared_data`` and skip cleanly when it is absent (set ``FCM_PEOPLE_DATA`` to point elsewhere)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_data_root() -> Path | None:
    env = os.environ.get("FCM_PEOPLE_DATA")
    root = Path(env) if env else REPO.parent / "shared" / "data"
    return root if root.is_dir() else None


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = shared_data_root()
    if root is None:
        pytest.skip("needs ../shared/data (or FCM_PEOPLE_DATA); not present here")
    return root
