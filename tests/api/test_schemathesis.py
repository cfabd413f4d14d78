"""Schemathesis over the OpenAPI schema: with an admin's bearer token no request gets a 5xx and every
documented answer matches its schema; without credentials everything but health, login, setup and the
e-stop answers 401."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error, response_schema_conformance

pytestmark = pytest.mark.slow

ANONYMOUS = {("GET", "/api/health"), ("POST", "/api/auth/login"), ("GET", "/api/auth/setup"),
             ("POST", "/api/auth/setup"), ("POST", "/api/estop")}
#: Revoking tokens is tested in test_auth; here it would revoke the run's own token.
#: A new password revokes the user's tokens (test_hardening_auth), the run's own among them.
SKIPPED = {("DELETE", "/api/auth/tokens/{token_id}"), ("PATCH", "/api/users/{user_id}")}
EXAMPLES = 12


def _operations(app):
    schema = schemathesis.openapi.from_asgi("/api/openapi.json", app)
    return [result.ok() for result in schema.get_all_operations()]


def _run(operation, headers, check) -> int:
    calls = 0

    @given(case=operation.as_strategy())
    @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    def run(case):
        nonlocal calls
        calls += 1
        check(case, case.call(headers=headers))

    run()
    return calls


def test_authenticated_run_finds_no_5xx_and_no_schema_violation(station_api):
    station_api.make_user("admin", "admin")
    headers = {"Authorization": station_api.bearer("admin").headers["Authorization"]}
    pid = station_api.client.post("/api/participants", json={"code": "FUZZ"}, headers=headers).json()["id"]
    station_api.client.post("/api/sessions", json={"participant_id": pid}, headers=headers)

    def check(case, response):
        case.validate_response(response, checks=[not_a_server_error, response_schema_conformance])

    total = 0
    operations = _operations(station_api.app)
    for op in operations:
        if (op.method.upper(), op.path) not in SKIPPED:
            total += _run(op, headers, check)
    assert len(operations) >= 40 and total >= 5 * len(operations)


def test_unauthenticated_run_gets_401_everywhere_but_the_open_routes(station_api):
    seen = set()

    def check(case, response):
        key = (case.operation.method.upper(), case.operation.path)
        seen.add(key)
        if key in ANONYMOUS:
            assert response.status_code < 500, (key, response.status_code, response.text)
        else:
            assert response.status_code == 401, (key, response.status_code, response.text)

    for op in _operations(station_api.app):
        _run(op, {}, check)
    assert seen >= ANONYMOUS and len(seen) >= 40
