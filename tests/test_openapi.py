"""The OpenAPI contract: what the schema documents, and schemathesis against the running app."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis import checks
from servers import ThreadServer, copy_models

from service.app import create_app
from service.settings import Settings

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ThreadServer]:
    # a copy of the models: schemathesis POSTs and DELETEs /v1/targets/{name}
    models = copy_models(tmp_path_factory.mktemp("openapi"))
    app = create_app(
        Settings(
            zenoh_enabled=False, models_dir=models, max_body_bytes=2 * 1024 * 1024, max_frame_pixels=1 << 20
        )
    )
    with ThreadServer(app) as running:
        yield running


@pytest.fixture(scope="module")
def schema(server: ThreadServer) -> dict[str, Any]:
    return httpx.get(f"{server.url}/openapi.json").json()


def _ref_name(content: dict[str, Any]) -> str:
    return content["schema"]["$ref"].rsplit("/", 1)[-1]


def test_every_operation_is_documented(schema: dict[str, Any]) -> None:
    assert set(schema["paths"]) == {
        "/healthz",
        "/readyz",
        "/metrics",
        "/v1/models",
        "/v1/detect",
        "/v1/targets",
        "/v1/targets/{name}",
        "/view/hold",
    }


def test_detect_documents_both_media_types(schema: dict[str, Any]) -> None:
    body = schema["paths"]["/v1/detect"]["post"]["requestBody"]
    assert body["required"] is True
    multipart = body["content"]["multipart/form-data"]["schema"]
    assert multipart["required"] == ["depth", "intrinsics"]
    assert multipart["properties"]["depth"]["format"] == "binary"
    assert {"color", "floor_plane", "sensor_height", "pitch", "roll", "frame_id"} <= set(
        multipart["properties"]
    )
    assert body["content"]["application/octet-stream"]["schema"]["format"] == "binary"


def test_detect_documents_results_and_errors(schema: dict[str, Any]) -> None:
    responses = schema["paths"]["/v1/detect"]["post"]["responses"]
    ok = responses["200"]["content"]
    assert _ref_name(ok["application/json"]) == "DetectResponse" and "image/png" in ok
    for status in ("400", "408", "413", "415", "422", "503"):
        assert _ref_name(responses[status]["content"]["application/json"]) == "ErrorResponse", status
    assert "Retry-After" in responses["503"]["headers"]
    assert _ref_name(
        schema["paths"]["/readyz"]["get"]["responses"]["503"]["content"]["application/json"]
    ) == ("ErrorResponse")
    components = schema["components"]["schemas"]
    assert set(components["ErrorResponse"]["required"]) == {"error"}
    assert set(components["ErrorBody"]["required"]) == {"code", "message"}
    assert {"frame_id", "domains", "timings"} <= set(components["DetectResponse"]["required"])
    assert "HTTPValidationError" not in components  # every error uses the one shape


def test_metrics_is_text(schema: dict[str, Any]) -> None:
    assert "text/plain" in schema["paths"]["/metrics"]["get"]["responses"]["200"]["content"]


# Refusals of schema-valid requests that JSON Schema cannot rule out, each for a reason it cannot
# state: the binary parts' contents (a decodable 16-bit depth image of at least 2 x 2 pixels, a
# colour image and masks of its size, a valid wire frame: bad_frame, payload_too_large past
# max_frame_pixels, bad_example for a mask that marks no person), a floor plane's geometry,
# examples whose files do not pair up, and the service's state (no such target or kept frame,
# a fixed target).  Every other refusal of a schema-valid request fails the test.
_CONTENT_FIELDS = ("depth", "color", "mask", "negative_depth", "negative_color", "negative_mask")
_STATE_CODES = {"not_found", "unknown_frame", "conflict"}
_INTEGRAL_FLOAT = re.compile(r"domain_id must be an integer, got -?[0-9]+\.0\b")


def _refusal_the_schema_cannot_rule_out(response: Any) -> bool:
    try:
        error = response.json()["error"]
    except (ValueError, KeyError, TypeError):
        return False
    code, message = error.get("code"), str(error.get("message", ""))
    if code in _STATE_CODES or code == "bad_example":  # the state, or what the images show
        return True
    if response.request.headers.get("content-type", "").startswith("application/octet-stream"):
        return code in ("bad_frame", "payload_too_large")  # the wire frame: binary
    if code in ("bad_frame", "payload_too_large"):
        return message.startswith(_CONTENT_FIELDS) or message.startswith("floor plane")
    if code == "bad_request":
        # examples whose files do not pair up; and JSON Schema's integers include 1.0, which
        # the references' parser (service.targets.references) refuses as not an int
        return "must come in" in message or bool(_INTEGRAL_FLOAT.search(message))
    return False


def accepts_schema_valid_data(ctx: Any, response: Any, case: schemathesis.Case) -> bool | None:
    """schemathesis' check that schema-valid data is accepted, less the refusals above."""
    if _refusal_the_schema_cannot_rule_out(response):
        return None
    return checks.positive_data_acceptance(ctx, response, case)


CHECKS = [
    checks.not_a_server_error,
    checks.status_code_conformance,
    checks.content_type_conformance,
    checks.response_headers_conformance,
    checks.response_schema_conformance,
    checks.unsupported_method,
    accepts_schema_valid_data,
]


def test_schemathesis_finds_no_server_error_and_no_schema_violation(server: ThreadServer) -> None:
    api = schemathesis.openapi.from_url(f"{server.url}/openapi.json")
    operations = [result.ok() for result in api.get_all_operations()]
    assert len(operations) == 10
    for operation in operations:
        examples = 30 if operation.method.upper() == "POST" else 5

        @given(case=operation.as_strategy())
        @settings(
            max_examples=examples,
            deadline=None,
            database=None,
            derandomize=True,
            suppress_health_check=list(HealthCheck),
        )
        def check(case: schemathesis.Case) -> None:
            case.call_and_validate(base_url=server.url, checks=CHECKS)

        check()
