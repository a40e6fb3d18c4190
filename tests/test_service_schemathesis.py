"""Property-based run over the app's own OpenAPI schema: no server error, no answer outside the schema."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from service.app import create_app
from service.registry import Registry
from service.settings import Settings
from service_support import AUTH, make_settings

# The schema is read from the app when this module loads; the libraries are put in by the fixture below
# (schemathesis' lazy fixture loader does not work with this pytest).
APP = create_app(Settings(_env_file=None, library_dir="/nonexistent/stopy", cache_dir="/nonexistent/stopy"))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module", autouse=True)
def served_libraries(tmp_path_factory, default_library):
    app_settings = make_settings(tmp_path_factory.mktemp("schemathesis"), max_footsteps=24)
    registry = Registry(app_settings, default_factory=lambda cache_dir: default_library)
    registry.load_all()  # the ASGI transport does not run the lifespan
    APP.state.settings, APP.state.registry = app_settings, registry
    yield


@schema.parametrize()
@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck), database=None)
def test_api_conforms_to_its_schema(case):
    case.call_and_validate(
        headers=AUTH,
        checks=[not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance],
    )
