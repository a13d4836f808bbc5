"""Shared fixtures.  Tests that need the real data in ``../shared/data`` are marked
``shared_data`` and skip cleanly when it is absent (set ``FCM_PEOPLE_DATA`` to point elsewhere).

Every test module, and within it every test, gets a state directory of its own
(``FCM_PEOPLE_STATE_DIR``, inherited by the services and commands the tests start): services
started for a module share the module's, a service or command started in a test gets the
test's, and no test reads or writes the user's enrolled targets or another test's."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def module_state_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    state = tmp_path_factory.mktemp("state")
    before = os.environ.get("FCM_PEOPLE_STATE_DIR")
    os.environ["FCM_PEOPLE_STATE_DIR"] = str(state)
    yield state
    if before is None:
        os.environ.pop("FCM_PEOPLE_STATE_DIR", None)
    else:
        os.environ["FCM_PEOPLE_STATE_DIR"] = before


@pytest.fixture(autouse=True)
def test_state_dir(module_state_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    state = tmp_path / "state"
    monkeypatch.setenv("FCM_PEOPLE_STATE_DIR", str(state))
    return state


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--run-slow", action="store_true", help="also run the tests marked slow")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked ``slow`` (minutes) run only with ``--run-slow`` or ``-m slow``."""
    if config.getoption("--run-slow") or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with --run-slow (or -m slow)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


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
