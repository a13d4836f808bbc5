"""The protocol's contract: real answers of a running service, as served, against the OpenAPI
schema it serves and through the client's parsers (``client.results``), with the same values.

One detection of a frame with a person in it (``tests/fixtures/person.pcd``, its person painted
in one colour and enrolled as a target, so that every field of a domain is filled), and one
refusal (the error payload, whose codes are :class:`client.errors.ErrorCode`).  The schema's
``$ref``s are resolved against its own components (OpenAPI 3.1: JSON Schema 2020-12).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import httpx
import numpy as np
import pytest
from fixture_frames import person_frame, person_mask
from servers import ThreadServer

from client.capture import CapturedFrame
from client.errors import ErrorCode, RequestRejected
from client.http import HttpClient
from client.results import DetectionResult, DomainResult, parse_enrolment, parse_result
from service.app import create_app
from service.settings import Settings

pytestmark = pytest.mark.integration  # a real uvicorn server

OCTET_STREAM = {"content-type": "application/octet-stream"}
NAVY, GREY = (20, 30, 120), (128, 128, 128)


def _draft_2020_12(document: dict[str, Any]) -> Any:
    """A validator of ``document``: jsonschema_rs (schemathesis' own), else jsonschema."""
    try:
        import jsonschema_rs
    except ImportError:
        jsonschema = pytest.importorskip("jsonschema")
        return jsonschema.Draft202012Validator(document)
    return jsonschema_rs.Draft202012Validator(document)


@pytest.fixture(scope="module")
def server() -> Iterator[ThreadServer]:
    with ThreadServer(create_app(Settings(zenoh_enabled=False))) as running:
        yield running


@pytest.fixture(scope="module")
def schema(server: ThreadServer) -> dict[str, Any]:
    response = httpx.get(f"{server.url}/openapi.json")
    assert response.status_code == 200
    document: dict[str, Any] = response.json()
    return document


@pytest.fixture(scope="module")
def validate(schema: dict[str, Any]) -> Callable[[str, str, str, Any], None]:
    """``validate(path, method, status, body)``: ``body`` against the JSON schema the served
    OpenAPI document gives that operation's ``status`` answer."""

    def check(path: str, method: str, status: str, body: Any) -> None:
        content = schema["paths"][path][method]["responses"][status]["content"]["application/json"]
        _draft_2020_12({**content["schema"], "components": schema["components"]}).validate(body)

    return check


@pytest.fixture(scope="module")
def painted() -> CapturedFrame:
    """``person.pcd`` with colour: its person navy, everything else grey."""
    frame = person_frame()
    color = np.empty((*frame.depth.shape, 3), np.uint8)
    color[...] = GREY
    color[person_mask()] = NAVY
    return replace(frame, color=color, frame_id="contract")


@pytest.fixture(scope="module")
def client(server: ThreadServer) -> Iterator[HttpClient]:
    with HttpClient(server.url, retries=0) as opened:
        yield opened


def _same_domain(parsed: DomainResult, served: dict[str, Any]) -> None:
    assert parsed.id == served["id"]
    assert parsed.bbox == tuple(served["bbox"])
    assert parsed.contour.dtype == np.int32 and parsed.contour.tolist() == served["contour"]
    assert parsed.centroid_m == tuple(served["centroid_m"])
    assert (parsed.height_m, parsed.width_m) == (served["height_m"], served["width_m"])
    assert parsed.pixel_count == served["pixel_count"]
    assert (parsed.human, parsed.is_human) == (served["human"], served["is_human"])
    assert (parsed.target, parsed.is_target, parsed.target_name) == (
        served.get("target"),
        served.get("is_target"),
        served.get("target_name"),
    )
    targets = served.get("targets", {})
    assert parsed.targets == {n: (m["membership"], m["is_target"]) for n, m in targets.items()}
    assert parsed.target_parts == {
        n: {p: (v["membership"], v["matched"]) for p, v in m["parts"].items()}
        for n, m in targets.items()
        if m.get("parts")
    }


def test_a_detection_is_the_schemas_detect_response_and_the_clients_result(
    server: ThreadServer,
    schema: dict[str, Any],
    validate: Callable[..., None],
    painted: CapturedFrame,
    client: HttpClient,
) -> None:
    enrolment = client.enrol("navy", [(painted, person_mask())])
    validate("/v1/targets/{name}", "post", "200", enrolment.raw)
    target, raw = parse_enrolment(enrolment.raw).target, enrolment.raw["target"]
    assert (target.name, target.threshold, target.fuzziness, target.fixed) == (
        raw["name"],
        raw["threshold"],
        raw["fuzziness"],
        raw["fixed"],
    )
    assert (target.n_positives, dict(target.negatives), target.date) == (
        raw["n_positives"],
        raw["negatives"],
        raw["date"],
    )

    response = httpx.post(
        f"{server.url}/v1/detect", content=painted.to_wire(frame_id="contract"), headers=OCTET_STREAM
    )
    assert response.status_code == 200, response.text
    served = response.json()
    validate("/v1/detect", "post", "200", served)
    documented = set(schema["components"]["schemas"]["DomainResult"]["properties"])
    assert all(set(domain) <= documented for domain in served["domains"])  # nothing undocumented

    parsed = parse_result(served)
    assert isinstance(parsed, DetectionResult) and parsed.ok and parsed.raw == served
    assert parsed.frame_id == served["frame_id"] == "contract"
    assert parsed.floor is not None
    plane = served["floor"]["plane"]
    assert parsed.floor.plane == (None if plane is None else tuple(plane))
    assert parsed.floor.source == served["floor"]["source"]
    assert parsed.timings == served["timings"] and "total_ms" in parsed.timings
    assert len(parsed.domains) == len(served["domains"])
    for domain, raw in zip(parsed.domains, served["domains"], strict=True):
        _same_domain(domain, raw)
    # a real person, scored against the enrolled target: every field of a domain is exercised
    (person,) = parsed.humans
    assert person.contour.shape[0] > 0 and "navy" in person.targets and person.target_name == "navy"

    # the client's own request gives the same answer, timings aside
    again = client.detect(painted, frame_id="contract")
    assert {k: v for k, v in again.raw.items() if k != "timings"} == {
        k: v for k, v in served.items() if k != "timings"
    }


def test_an_error_is_the_schemas_error_response_and_the_clients_error(
    server: ThreadServer, schema: dict[str, Any], validate: Callable[..., None], client: HttpClient
) -> None:
    components = schema["components"]["schemas"]
    code_schema = components["ErrorBody"]["properties"]["code"]
    name = code_schema["$ref"].rsplit("/", 1)[-1]
    assert components[name]["enum"] == [code.value for code in ErrorCode]  # one vocabulary

    response = httpx.post(f"{server.url}/v1/detect", content=b"not a wire frame", headers=OCTET_STREAM)
    served = response.json()
    validate("/v1/detect", "post", str(response.status_code), served)
    code = ErrorCode(served["error"]["code"])
    assert code is ErrorCode.BAD_FRAME and code.http_status == response.status_code == 400

    parsed = parse_result(served, status=response.status_code)
    assert not parsed.ok and parsed.error is not None and parsed.raw == served
    assert isinstance(parsed.error, RequestRejected)
    assert (parsed.error.code, parsed.error.message, parsed.error.status) == (
        code,
        served["error"]["message"],
        400,
    )
    with pytest.raises(RequestRejected) as refused:
        client.detect(b"not a wire frame")
    assert (refused.value.code, refused.value.message) == (code, served["error"]["message"])
