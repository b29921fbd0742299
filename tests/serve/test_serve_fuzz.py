"""Property-based fuzzing of the HTTP API from its own OpenAPI schema (schemathesis): whatever a
client sends that the schema allows (and much that it does not), the service never answers 5xx.

Bounded: a few examples per operation, in-process (no sockets), a short request timeout.
"""
import pytest

schemathesis = pytest.importorskip("schemathesis")
pytest.importorskip("httpx2")

from hypothesis import HealthCheck, settings

from cprpn.serve import Limits, create_app

APP = create_app(Limits(workers=2, request_timeout_s=10.0, max_upload_bytes=256 * 1024))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=12, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_server_errors(case):
    response = case.call()
    assert response.status_code < 500, (case.method, case.path, response.status_code,
                                        response.text[:300])
    if response.status_code >= 400:
        assert set(response.json()) == {"error"}
