"""Who may change targets: the API token over HTTP and Zenoh, and the start-up messages.

One service (real uvicorn, real Zenoh peer on loopback) with a token and ``token_for_detect``;
the settings alone for the open/closed rules without a token; ``fcm-people serve`` for the
start-up warning and the one-line refusal of a bad model file.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fuzzing import two_people
from servers import ThreadServer, copy_models, free_port, peer_settings, run_cli

from client.errors import DetectTimeout, RequestRejected
from client.http import HttpClient
from client.wire import encode_frame
from client.zenoh_sender import ZenohSender
from service.app import EXIT_BAD_MODEL, create_app
from service.auth import check_token, startup_warnings, token_of
from service.errors import ErrorCode, ServiceFault
from service.settings import Settings

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

TOKEN = "s3cret-token-for-the-tests"
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0


@pytest.fixture(scope="module")
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(scope="module")
def server(endpoint: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ThreadServer]:
    folder = tmp_path_factory.mktemp("access")
    settings = peer_settings(copy_models(folder), endpoint, folder, api_token=TOKEN, token_for_detect=True)
    with ThreadServer(create_app(settings)) as served:
        yield served


@pytest.fixture(scope="module")
def wire() -> bytes:
    frame = two_people()
    assert frame.floor is not None
    return encode_frame(
        frame.depth, intrinsics=frame.intrinsics.as_tuple(), floor_plane=frame.floor.as_tuple()
    )


def _code(response: httpx.Response) -> str:
    return str(response.json()["error"]["code"])


def test_http_target_changes_need_the_token(server: ThreadServer) -> None:
    url = f"{server.url}/v1/targets/nobody"
    missing = httpx.delete(url)
    assert missing.status_code == 401 and _code(missing) == "unauthorized"
    assert missing.headers["www-authenticate"] == "Bearer"
    wrong = httpx.delete(url, headers={"Authorization": "Bearer not-the-token-at-all"})
    assert wrong.status_code == 403 and _code(wrong) == "forbidden"
    basic = httpx.delete(url, headers={"Authorization": "Basic dXNlcjpwYXNz"})
    assert basic.status_code == 403
    right = httpx.delete(url, headers={"Authorization": f"Bearer {TOKEN}"})
    assert right.status_code == 404 and _code(right) == "not_found"  # past the check
    enrol = httpx.post(url, json={"examples": []})
    assert enrol.status_code == 401
    assert httpx.get(f"{server.url}/v1/targets").status_code == 200  # listing stays open


def test_http_detection_with_token_for_detect(server: ThreadServer, wire: bytes) -> None:
    headers = {"content-type": "application/octet-stream"}
    refused = httpx.post(f"{server.url}/v1/detect", content=wire, headers=headers)
    assert refused.status_code == 401 and refused.headers["connection"] == "close"  # body unread
    with HttpClient(server.url, token=TOKEN, timeout=WAIT) as client:
        assert len(client.detect(wire).domains) == 2
        with pytest.raises(RequestRejected) as info:
            client.delete_target("nobody")
        assert info.value.code == "not_found"
    with HttpClient(server.url, token="a-wrong-token-of-some-length", timeout=WAIT) as client:
        with pytest.raises(RequestRejected) as info:
            client.delete_target("nobody")
        assert info.value.code == "forbidden" and info.value.status == 403


def _ask_until_answered(sender: ZenohSender) -> RequestRejected:
    deadline = time.monotonic() + WAIT
    while True:  # until the targets queryable answers (its declaration may come a little later)
        try:
            sender.delete_target("nobody", timeout=1.0)
        except RequestRejected as exc:
            return exc
        except DetectTimeout:
            assert time.monotonic() < deadline, "the targets queryable never answered"
            time.sleep(0.05)
        else:
            raise AssertionError("deleted a target that does not exist")


def test_zenoh_target_queries_and_detection_need_the_token(
    server: ThreadServer, endpoint: str, wire: bytes
) -> None:
    with ZenohSender("r1", mode="peer", connect=[endpoint], overrides=NO_SCOUTING) as anonymous:
        assert _ask_until_answered(anonymous).code == "unauthorized"
        with pytest.raises(RequestRejected) as info:
            anonymous.detect(wire, timeout=WAIT)
        assert info.value.code == "unauthorized"
        assert anonymous.targets(timeout=WAIT) == []  # listing stays open
        # a published frame is answered with the error on the robot's results key
        assert anonymous.wait_for_service(WAIT)
        with pytest.raises(RequestRejected) as info:
            anonymous.send_and_wait(wire, timeout=WAIT)
        assert info.value.code == "unauthorized"
    wrong = "wrong-token-12345678"
    with ZenohSender("r2", mode="peer", connect=[endpoint], overrides=NO_SCOUTING, token=wrong) as bad:
        assert _ask_until_answered(bad).code == "forbidden"
    # the token goes with target queries only, unless the robot is told to send it with frames
    with ZenohSender("r3", mode="peer", connect=[endpoint], overrides=NO_SCOUTING, token=TOKEN) as admin:
        assert _ask_until_answered(admin).code == "not_found"
        with pytest.raises(RequestRejected) as info:
            admin.detect(wire, timeout=WAIT)
        assert info.value.code == "unauthorized"
    with ZenohSender(
        "r4", mode="peer", connect=[endpoint], overrides=NO_SCOUTING, token=TOKEN, token_with_frames=True
    ) as good:
        assert _ask_until_answered(good).code == "not_found"
        assert len(good.detect(wire, timeout=WAIT).domains) == 2
        assert good.wait_for_service(WAIT)
        assert len(good.send_and_wait(wire, timeout=WAIT).domains) == 2


def test_without_a_token_target_changes_are_open_on_loopback_only() -> None:
    def allowed(**fields: object) -> bool:
        settings = Settings(zenoh_enabled=False, **fields)  # type: ignore[arg-type]
        try:
            check_token(None, None, action="x", loopback=settings.http_loopback)
        except ServiceFault as fault:
            assert fault.code is ErrorCode.FORBIDDEN and "FCM_PEOPLE_API_TOKEN" in fault.message
            return False
        return True

    assert allowed(host="127.0.0.1") and allowed(host="::1") and allowed(host="localhost")
    assert not allowed(host="0.0.0.0") and not allowed(host="192.168.1.20")
    warnings = startup_warnings(Settings(host="0.0.0.0"))
    assert len(warnings) == 1 and all("FCM_PEOPLE_API_TOKEN" in w for w in warnings)
    assert startup_warnings(Settings(host="0.0.0.0", api_token=TOKEN)) == []
    assert startup_warnings(Settings(zenoh_enabled=False)) == []


def test_token_settings_and_parsing(tmp_path: Path) -> None:
    path = tmp_path / "token"
    path.write_text(TOKEN + "\n")
    assert Settings(api_token_file=path).api_token.get_secret_value() == TOKEN  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="at least 16"):
        Settings(api_token="short")
    with pytest.raises(ValueError, match="ASCII"):
        Settings(api_token="é" * 20)  # HTTP headers could never carry it
    with pytest.raises(ValueError, match="needs api_token"):
        Settings(token_for_detect=True)
    assert str(Settings(api_token=TOKEN)).count(TOKEN) == 0  # never printed
    assert token_of(None) is None and token_of("") is None
    assert token_of(f"Bearer {TOKEN}") == TOKEN and token_of(f"bearer  {TOKEN} ".encode()) == TOKEN
    assert token_of("Basic abc") == "" and token_of(b"\xff") == ""


def test_serve_refuses_a_bad_model_in_one_line(tmp_path: Path) -> None:
    models = copy_models(tmp_path)
    text = (models / "shape-default.json").read_text()
    (models / "shape-default.json").write_text(text[: len(text) // 2])  # truncated
    done = run_cli("serve", "--no-zenoh", "--port", str(free_port()), "--models", str(models))
    assert done.returncode == EXIT_BAD_MODEL, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert "shape-default.json" in lines[0] and "not a readable JSON model file" in lines[0]
    data = json.loads(text)
    data["centres"] = [[1.0, 2.0]]
    (models / "shape-default.json").write_text(json.dumps(data))
    done = run_cli("serve", "--no-zenoh", "--port", str(free_port()), "--models", str(models))
    assert done.returncode == EXIT_BAD_MODEL and len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_zenoh_counts_as_loopback_only_when_nothing_off_this_machine_can_reach_it() -> None:
    from client.zenoh_sender import zenoh_config
    from service.zenoh_front.options import loopback_only

    quiet = {"scouting/multicast/enabled": False}

    def conf(**kwargs: object) -> object:
        return zenoh_config(mode="peer", config_file=None, **kwargs)  # type: ignore[arg-type]

    assert loopback_only(conf(listen=["tcp/127.0.0.1:7447"], connect=[], overrides=quiet))
    assert loopback_only(conf(listen=["tcp/[::1]:7447"], connect=[], overrides=quiet))
    # zenoh's default listens on every interface; multicast scouting finds peers on the network
    assert not loopback_only(conf(listen=[], connect=[], overrides=quiet))
    assert not loopback_only(conf(listen=["tcp/127.0.0.1:7447"], connect=[], overrides={}))
    # a router, even on loopback, relays whatever reaches it
    assert not loopback_only(
        conf(listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"], overrides=quiet)
    )
    assert not loopback_only(conf(listen=["tcp/0.0.0.0:7447"], connect=[], overrides=quiet))
