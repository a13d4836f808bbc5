"""``fcm-people enrol --to`` and ``fcm-people targets`` as an operator runs them, against a real service.

One service for the module: ``fcm-people serve`` in its own process (:class:`servers.ServeProcess`)
on a copy of ``models/`` in a temporary directory, HTTP on a free loopback port and Zenoh in peer
mode listening on another, scouting off (the same JSON5 file is given to the CLI's ``--config``).
Every command runs as a subprocess (``python -m service.cli``); the tests check what the service
then does with the library's :class:`HttpClient`.

Frames, as in ``tests/test_client_enrolment.py``: the real depth of ``tests/fixtures/person.pcd``
(domain 0 is the person, head and shoulders; domain 1 is not human) with a colour image whose
person domain is painted with seeded noise around a navy or a red, the rest flat dark grey,
written as the PNG files an operator would give.
"""

from __future__ import annotations

import json
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path

import cv2
import fixture_frames
import numpy as np
import pytest
from servers import ServeProcess, copy_models, free_port, run_cli, zenoh_config_file

from client.capture import CapturedFrame
from client.http import HttpClient

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

REPO = Path(__file__).resolve().parents[1]
NAVY, RED = (30, 40, 110), (190, 40, 35)
WAIT = 20.0


def run(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return run_cli(*args, timeout=timeout)


def one_error_line(result: subprocess.CompletedProcess[str], command: str, status: int = 1) -> str:
    """The one ``fcm-people COMMAND: error: ...`` line of a failed command (no traceback)."""
    assert result.returncode == status, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fcm-people {command}: error: "), result.stderr
    return lines[0]


# --------------------------------------------------------------------------------------------
# the service
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def zenoh_conf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return zenoh_config_file(tmp_path_factory.mktemp("zenoh"))


@pytest.fixture(scope="module")
def models_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return copy_models(tmp_path_factory.mktemp("cli-enrol"))


@pytest.fixture(scope="module")
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(scope="module")
def service(models_dir: Path, endpoint: str, zenoh_conf: Path) -> Iterator[ServeProcess]:
    args = [
        "--models",
        str(models_dir),
        "--state-dir",
        str(models_dir),
        "--mode",
        "peer",
        "--listen",
        endpoint,
        "--config",
        str(zenoh_conf),
    ]
    with ServeProcess([*args, "--workers", "1"]) as served:
        yield served
    assert served.returncode == 0, served.output


@pytest.fixture()
def http(service: ServeProcess) -> Iterator[HttpClient]:
    """The library's client of the service; every target enrolled during the test is deleted after it."""
    with HttpClient(service.url, timeout=WAIT) as client:
        yield client
        for target in client.targets():
            client.delete_target(target.name)


@pytest.fixture(scope="module")
def zenoh_args(endpoint: str, zenoh_conf: Path) -> list[str]:
    return ["--to", "zenoh", "--connect", endpoint, "--config", str(zenoh_conf), "--timeout", str(WAIT)]


# --------------------------------------------------------------------------------------------
# frames, as files
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def person() -> CapturedFrame:
    return fixture_frames.person_frame()


@pytest.fixture(scope="module")
def person_mask() -> np.ndarray:
    """The person domain's exact pixels (domain 0, the one human of the frame)."""
    return fixture_frames.person_mask()


def painted(
    person: CapturedFrame, person_mask: np.ndarray, clothes: tuple[int, int, int], seed: int
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    colour = np.full((*person.shape, 3), 60, np.uint8)
    n = int(person_mask.sum())
    colour[person_mask] = np.clip(rng.normal(clothes, 12.0, (n, 3)), 0, 255).astype(np.uint8)
    return colour


@pytest.fixture(scope="module")
def files(
    person: CapturedFrame, person_mask: np.ndarray, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, str]:
    """``depth``, ``navy``/``red`` colour images, ``mask`` (the person's bounding box: rough, as an
    operator draws it), ``empty`` (an all-zero mask) and ``intrinsics``."""
    folder = tmp_path_factory.mktemp("frames")
    ys, xs = np.nonzero(person_mask)
    box = np.zeros(person.shape, np.uint8)
    box[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1] = 255
    images = {
        "depth": person.depth,
        "navy": painted(person, person_mask, NAVY, 0)[:, :, ::-1],
        "red": painted(person, person_mask, RED, 0)[:, :, ::-1],
        "mask": box,
        "empty": np.zeros(person.shape, np.uint8),
    }
    out = {}
    for name, image in images.items():
        out[name] = str(folder / f"{name}.png")
        assert cv2.imwrite(out[name], image)
    out["intrinsics"] = ",".join(repr(v) for v in person.intrinsics.as_tuple())
    return out


@pytest.fixture(scope="module")
def frame(person: CapturedFrame, person_mask: np.ndarray) -> object:
    """A new frame of the same person (other noise): ``frame(clothes, seed, frame_id)``."""

    def make(clothes: tuple[int, int, int], seed: int, frame_id: str) -> CapturedFrame:
        colour = painted(person, person_mask, clothes, seed)
        return CapturedFrame(
            depth=person.depth, intrinsics=person.intrinsics, color=colour, frame_id=frame_id
        )

    return make


def example(files: dict[str, str], colour: str = "navy", mask: str = "mask") -> list[str]:
    return [
        "--depth",
        files["depth"],
        "--color",
        files[colour],
        "--mask",
        files[mask],
        "--intrinsics",
        files["intrinsics"],
    ]


# --------------------------------------------------------------------------------------------
# enrol --to, targets
# --------------------------------------------------------------------------------------------


def test_enrol_over_http_from_files_then_listed_and_the_next_detection_carries_it(
    service: ServeProcess, http: HttpClient, files: dict[str, str], frame: object
) -> None:
    enrolled = run("enrol", "navy", *example(files), "--to", service.url)
    assert enrolled.returncode == 0, enrolled.stderr
    assert f"target navy enrolled on {service.url}: 1 positive(s)" in enrolled.stdout
    assert "positive depth.png: domain 0" in enrolled.stdout
    assert "generic 152" in enrolled.stdout and "threshold 0.65" in enrolled.stdout

    listed = run("targets", "--to", service.url)
    assert listed.returncode == 0, listed.stderr
    (line,) = listed.stdout.strip().splitlines()
    assert line.startswith("navy  threshold 0.65  fuzziness 2.0  positives 1  negatives given 0"), line
    as_json = run("targets", "--to", service.url, "--json")
    assert as_json.returncode == 0, as_json.stderr
    (target,) = json.loads(as_json.stdout)["targets"]
    assert (target["name"], target["n_positives"], target["fixed"]) == ("navy", 1, False)
    assert target["provenance"]["examples"][0]["frame_id"] == "depth.png"

    found = http.detect(frame(NAVY, 1, "after-http")).domains[0]  # type: ignore[operator]
    assert found.target_name == "navy" and found.is_target and found.targets["navy"][1]

    # again, with --json: the service's reply, which says the profile was replaced
    again = run("enrol", "navy", *example(files), "--threshold", "0.6", "--to", service.url, "--json")
    assert again.returncode == 0, again.stderr
    reply = json.loads(again.stdout)
    assert (
        reply["replaced"] is True and reply["target"]["threshold"] == 0.6 and reply["timings"]["total_ms"] > 0
    )


def test_enrol_over_zenoh_with_a_domain_id_then_delete_over_zenoh(
    http: HttpClient, files: dict[str, str], frame: object, zenoh_args: list[str]
) -> None:
    files_with_id = ["--depth", files["depth"], "--color", files["red"], "--domain-id", "0"]
    enrolled = run(
        "enrol",
        "red",
        *files_with_id,
        "--intrinsics",
        files["intrinsics"],
        "--sensor-height",
        "0.8",
        *zenoh_args,
    )
    assert enrolled.returncode == 0, enrolled.stderr
    assert "target red enrolled on zenoh: 1 positive(s)" in enrolled.stdout
    (target,) = http.targets()
    assert target.name == "red" and target.provenance["examples"][0]["selected_by"] == "domain_id"
    found = http.detect(frame(RED, 2, "after-zenoh")).domains[0]  # type: ignore[operator]
    assert found.target_name == "red" and found.is_target
    listed = run("targets", *zenoh_args)  # the listing over Zenoh is the HTTP one
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout.startswith("red  threshold 0.65") and len(listed.stdout.splitlines()) == 1
    as_json = run("targets", "--json", *zenoh_args)
    assert json.loads(as_json.stdout)["targets"][0]["name"] == "red"

    deleted = run("targets", "--delete", "red", *zenoh_args)
    assert deleted.returncode == 0, deleted.stderr
    assert deleted.stdout.strip() == "target red deleted"
    assert http.targets() == []
    assert http.detect(frame(RED, 3, "after-delete")).domains[0].targets == {}  # type: ignore[operator]


def test_enrol_by_reference_after_a_detection_over_http_and_zenoh(
    service: ServeProcess, http: HttpClient, frame: object, zenoh_args: list[str]
) -> None:
    # a frame id with '/' in it: --ref splits the robot at the first '/' and the domain at the last
    seen = http.detect(frame(NAVY, 4, "site1/000042"))  # type: ignore[operator]
    assert seen.frame_id == "site1/000042" and seen.humans[0].id == 0
    enrolled = run("enrol", "navy", "--ref", "http/site1/000042/0", "--to", service.url)
    assert enrolled.returncode == 0, enrolled.stderr
    assert "positive http/site1/000042: domain 0" in enrolled.stdout
    assert http.detect(frame(NAVY, 5, "ref-next")).domains[0].is_target  # type: ignore[operator]

    # the same kept frame, by reference over Zenoh, with a negative: the non-human domain 1 is refused
    refused = run(
        "enrol", "other", "--ref", "http/site1/000042/0", "--negative-ref", "http/site1/000042/1", *zenoh_args
    )
    assert "bad_example" in one_error_line(refused, "enrol")
    by_zenoh = run("enrol", "navy", "--ref", "http/site1/000042/0", "--json", *zenoh_args)
    assert by_zenoh.returncode == 0, by_zenoh.stderr
    reply = json.loads(by_zenoh.stdout)
    assert (
        reply["replaced"] is True
        and reply["target"]["provenance"]["examples"][0]["selected_by"] == "reference"
    )
    assert [t.name for t in http.targets()] == ["navy"]


def test_delete_over_http(service: ServeProcess, http: HttpClient, files: dict[str, str]) -> None:
    assert run("enrol", "navy", *example(files), "--to", service.url).returncode == 0
    deleted = run("targets", "--to", service.url, "--delete", "navy", "--json")
    assert deleted.returncode == 0, deleted.stderr
    assert json.loads(deleted.stdout) == {"deleted": "navy"}
    assert http.targets() == []
    listed = run("targets", "--to", service.url)
    assert listed.returncode == 0 and listed.stdout.strip() == f"no targets on {service.url}"


# --------------------------------------------------------------------------------------------
# errors: one line, non-zero
# --------------------------------------------------------------------------------------------


def test_service_refusals_give_one_line_with_the_code_and_message(
    service: ServeProcess, http: HttpClient, files: dict[str, str], zenoh_args: list[str]
) -> None:
    cases = [
        (
            ["enrol", "navy", *example(files, mask="empty"), "--to", service.url],
            "enrol",
            "HTTP 422 bad_example: ",
            "mask is empty",
        ),
        (
            ["enrol", "navy", *example(files, mask="empty"), *zenoh_args],
            "enrol",
            "error: bad_example: ",
            "mask is empty",
        ),
        (
            ["enrol", "navy", "--ref", "http/never-sent/0", "--to", service.url],
            "enrol",
            "HTTP 422 unknown_frame: ",
            "never-sent",
        ),
        (
            ["enrol", "navy", "--ref", "r9/never-sent/0", *zenoh_args],
            "enrol",
            "error: unknown_frame: ",
            "never-sent",
        ),
        (["enrol", "Navy", *example(files), "--to", service.url], "enrol", "bad_name", "a-z, 0-9"),
        (
            ["enrol", "navy", *example(files), "--threshold", "2", "--to", service.url],
            "enrol",
            "bad_request",
            "threshold",
        ),
        (["targets", "--to", service.url, "--delete", "nobody"], "targets", "HTTP 404 not_found: ", "nobody"),
        (["targets", "--delete", "nobody", *zenoh_args], "targets", "error: not_found: ", "nobody"),
    ]
    for argv, command, code, words in cases:
        line = one_error_line(run(*argv), command)
        assert code in line and words in line, line
    assert http.targets() == []

    # --json: the service's error payload on stdout as well
    as_json = run("enrol", "navy", "--ref", "http/never-sent/0", "--to", service.url, "--json")
    one_error_line(as_json, "enrol")
    payload = json.loads(as_json.stdout)
    assert payload["error"]["code"] == "unknown_frame" and "never-sent" in payload["error"]["message"]


def test_no_service_gives_one_line(files: dict[str, str], zenoh_conf: Path) -> None:
    refused = run("enrol", "navy", *example(files), "--to", f"http://127.0.0.1:{free_port()}")
    assert "cannot reach" in one_error_line(refused, "enrol") and "Connection refused" in refused.stderr

    # a server that accepts the connection and never answers: the read times out
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        url = f"http://127.0.0.1:{silent.getsockname()[1]}"
        for argv in (["enrol", "navy", *example(files), "--to", url], ["targets", "--to", url]):
            line = one_error_line(run(*argv, "--timeout", "0.5"), argv[0])
            assert "did not answer in time" in line, line

    # Zenoh with nobody there: not seen within --wait, or (--wait 0) no answer within --timeout
    lonely = ["--to", "zenoh", "--listen", f"tcp/127.0.0.1:{free_port()}", "--config", str(zenoh_conf)]
    unseen = run("enrol", "navy", *example(files), *lonely, "--wait", "0.5")
    assert "no service seen over Zenoh within 0.5 s" in one_error_line(unseen, "enrol")
    silent_zenoh = run("targets", "--delete", "navy", *lonely, "--wait", "0", "--timeout", "0.5")
    assert "no service answered" in one_error_line(silent_zenoh, "targets")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["enrol", "navy", "--ref", "r1/f1/0"], "--ref: only with --to http://HOST:PORT or --to zenoh"),
        (["enrol", "navy", "DEPTH", "--connect", "tcp/127.0.0.1:7447"], "--connect: only with --to"),
        (["enrol", "navy", "--ref", "r1/f1/0", "DEPTH", "--to", "zenoh"], "either as files or as --ref"),
        (
            ["enrol", "navy", "--negative-ref", "r1/f1/0", "--to", "zenoh"],
            "--negative-ref needs at least one --ref",
        ),
        (["enrol", "navy", "--ref", "r1/f1", "--to", "zenoh"], "expected ROBOT/FRAME_ID/DOMAIN_ID"),
        (["enrol", "navy", "--ref", "r1/f1/x", "--to", "zenoh"], "expected ROBOT/FRAME_ID/DOMAIN_ID"),
        (["enrol", "navy", "--to", "zenoh"], "give at least one example"),
        (["enrol", "navy", "DEPTH", "--to", "ftp://host"], "--to: expected http://HOST:PORT or zenoh"),
        (
            ["enrol", "navy", "DEPTH", "--to", "http://127.0.0.1:1", "--key-prefix", "x"],
            "--key-prefix: only with --to zenoh",
        ),
        (
            ["enrol", "navy", "DEPTH", "--to", "http://127.0.0.1:1", "--models", "m"],
            "--models is for enrolment from files",
        ),
        (
            [
                "enrol",
                "navy",
                "--depth",
                "missing.png",
                "--color",
                "missing.png",
                "--mask",
                "missing.png",
                "--intrinsics",
                "1,1,0,0",
                "--to",
                "http://127.0.0.1:1",
            ],
            "depth: cannot read missing.png",
        ),
        (
            [
                "enrol",
                "navy",
                "--depth",
                "COLOUR",
                "--color",
                "COLOUR",
                "--mask",
                "COLOUR",
                "--intrinsics",
                "1,1,0,0",
                "--to",
                "http://127.0.0.1:1",
            ],
            "expected a 16-bit single-channel depth",
        ),
        (
            ["targets", "--to", "http://127.0.0.1:1", "--connect", "tcp/127.0.0.1:7447"],
            "--connect: only with --to zenoh",
        ),
    ],
)
def test_bad_arguments_give_one_line_before_any_request(
    argv: list[str], words: str, files: dict[str, str]
) -> None:
    depth = ["--depth", files["depth"], "--color", files["navy"], "--mask", files["mask"]]
    depth += ["--intrinsics", files["intrinsics"]]
    expanded: list[str] = []
    for arg in argv:
        expanded += depth if arg == "DEPTH" else [files["navy"] if arg == "COLOUR" else arg]
    line = one_error_line(run(*expanded), argv[0], status=2)
    assert words in line, line


def test_without_to_enrol_writes_the_profile_into_the_state_directory(
    files: dict[str, str], tmp_path: Path
) -> None:
    models, state = copy_models(tmp_path), tmp_path / "state"
    local = run("enrol", "navy", *example(files), "--models", str(models), "--state-dir", str(state))
    assert local.returncode == 0, local.stderr
    assert "target navy enrolled: 1 positive(s)" in local.stdout
    assert json.loads((state / "targets" / "navy.json").read_text())["threshold"] == 0.65
    assert not (models / "targets").exists()  # nothing written beside the models
