"""schemathesis against the server's own OpenAPI document (in-process ASGI, a real SQLite file):
requests generated from the schema for every operation, sent as an anonymous caller and as a
logged-in operator (cookie and CSRF header). Checked: no 5xx, and every response the schema
describes matches it. (The app is built at import: schemathesis reads the schema at collection.)"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import response_schema_conformance

from server.app import bootstrap, create_app
from server.auth import add_user
from server.settings import Settings
from tests.server_fixtures import PASSWORD, login

ROOT = Path(__file__).resolve().parents[2]
_ctx, _ = bootstrap(
    Settings(data_dir=Path(tempfile.mkdtemp(prefix="schemathesis-")), dev_mode=True, viewer=False)
)
with _ctx.db.session() as _s:
    add_user(_s, "olga", PASSWORD, "operator")
APP = create_app(_ctx, connect_rigs=False)
_client = TestClient(APP)
_headers = {"X-CSRF-Token": login(_client, "olga", PASSWORD)}
_client.post(
    "/api/plans",
    files={"file": ("t.json", (ROOT / "plans" / "traelen.json").read_bytes())},
    headers=_headers,
)
_client.post("/api/rounds", json={"plan_id": 1}, headers=_headers)
_cookies = dict(_client.cookies.items())

schema = schemathesis.openapi.from_asgi("/openapi.json", APP)
CHECKS = [not_a_server_error, response_schema_conformance]


OPERATIONS = [result.ok() for result in schema.get_all_operations()]
"""Every operation of the schema, a test of its own by its label (``GET /api/rounds``): not
schemathesis' own parametrize, whose items all share one test id under pytest 9.2, so that
``--dist loadgroup`` ran one of 35 (``tests/scheduling.py``)."""


@pytest.mark.parametrize("operation", OPERATIONS, ids=lambda op: op.label)
def test_no_server_error_and_responses_match_the_schema(operation) -> None:  # type: ignore[no-untyped-def]
    """Requests that fit the schema and, as schemathesis' own parametrize drew them too,
    requests that do not: malformed bodies, wrong types, values out of their bounds (none for
    an operation that takes no input: those draws are rejected, the fitting ones stay)."""
    cases = st.one_of(
        operation.as_strategy(generation_mode=GenerationMode.POSITIVE),
        operation.as_strategy(generation_mode=GenerationMode.NEGATIVE),
    )

    @given(case=cases)
    @settings(
        max_examples=15,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        database=None,  # one inner function for every operation: no replay across them
    )
    def check(case) -> None:  # type: ignore[no-untyped-def]
        case.call_and_validate(checks=CHECKS)  # anonymous: 401 everywhere but login
        if (case.method, case.path) == ("POST", "/api/auth/logout"):
            return  # would end the session the other operations are tried with
        response = case.call_and_validate(checks=CHECKS, headers=_headers, cookies=_cookies)
        if case.path != "/api/auth/login":
            assert response.status_code != 401, "the operator's session must stay valid"

    check()


def test_every_operation_is_tried() -> None:
    """The tests above are the operations of the app's OpenAPI document, each once."""
    paths = APP.openapi()["paths"]
    operations = [f"{m.upper()} {path}" for path, item in paths.items() for m in item]
    labels = [op.label for op in OPERATIONS]
    assert sorted(labels) == sorted(operations) and len(set(labels)) == len(labels) >= 30
