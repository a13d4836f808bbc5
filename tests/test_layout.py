"""The package's layering: the client (the protocol and the robot side) never imports the service,
so that a robot installs and runs it without the service's dependencies; the service's core (the
paper's stages) imports neither a web framework nor a front end."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def _offenders(folder: str, forbidden: tuple[str, ...]) -> list[str]:
    found = []
    for path in sorted((REPO / folder).rglob("*.py")):
        for name in sorted(_imports(path)):
            if name.split(".")[0] in forbidden or name.startswith(forbidden):
                found.append(f"{path.relative_to(REPO)}: {name}")
    return found


def test_the_client_never_imports_the_service() -> None:
    assert _offenders("client", ("service",)) == []


@pytest.mark.parametrize(
    "forbidden", ["fastapi", "starlette", "uvicorn", "zenoh", "service.api", "service.zenoh_front"]
)
def test_the_core_imports_no_front_end(forbidden: str) -> None:
    assert _offenders("service/core", (forbidden,)) == []


def test_the_lock_pins_every_dependency_of_the_project_and_its_tests() -> None:
    import re
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    wanted = [*project["dependencies"], *project["optional-dependencies"]["test"]]

    def name(requirement: str) -> str:
        return re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0].lower().replace("_", "-")

    pinned = {}
    for line in (REPO / "requirements.lock").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            package, _, version = line.partition("==")
            pinned[name(package)] = version
    assert all(pinned.values()), "every line of requirements.lock is NAME==VERSION"
    assert sorted(name(r) for r in wanted if name(r) not in pinned and "win32'" not in r) == []


STAGES = (
    "labelling floor floor_fit gating candidates heads person_checks backproject contour fourier "
    "features fcm colour detector results"
).split()


@pytest.mark.parametrize("stage", STAGES)
def test_every_stage_module_cites_the_paper_in_its_references(stage: str) -> None:
    import importlib

    doc = importlib.import_module(f"service.core.{stage}").__doc__ or ""
    assert "\nReferences\n----------\n.. [1] The paper" in doc and "§" in doc.split("References")[1]
