"""Property-based fuzz of the OpenAPI schema, in process (schemathesis): no
request, valid or not, gets a 5xx, and answers match the documented schema.

The app runs with its dispatcher off and small caps, so whatever the fuzzer
manages to queue is never executed (and a full queue answers 429).
"""
from __future__ import annotations

import tempfile

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (content_type_conformance, response_schema_conformance,
                                               status_code_conformance)

from service.app import create_app
from svc_helpers import service_settings

_DATA = tempfile.TemporaryDirectory(prefix="biaxdem-fuzz-")
app = create_app(service_settings(_DATA.name, dispatch=False, max_queued_runs=20))
schema = schemathesis.openapi.from_asgi("/openapi.json", app)

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])
def test_api_never_answers_5xx(case):
    case.call_and_validate(checks=CHECKS)
