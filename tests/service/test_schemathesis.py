"""Property-based requests generated from the OpenAPI schema: the live API never answers 5xx."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error

from demcal.storage.database import create_database_engine, create_session_factory
from demcal.storage.keys import create_key
from devtools.processes import UNLIMITED_RATES, free_port, service_environment, start, wait_until_healthy

MAX_EXAMPLES = 60


@pytest.fixture(scope="module")
def live_api(tmp_path_factory):
    directory = tmp_path_factory.mktemp("schemathesis")
    # Hundreds of generated requests with one key: the rate limits have their own test.
    environment = service_environment(directory, directory / "packings", **UNLIMITED_RATES)
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    with create_session_factory(engine).begin() as session:
        key = create_key(session, "lab-a")
    engine.dispose()
    port = free_port()
    api = start("demcal.service", environment, directory / "api.log", "--port", str(port))
    url = f"http://127.0.0.1:{port}"
    wait_until_healthy(url)
    yield url, key
    api.terminate()
    api.wait(timeout=30)


@pytest.mark.slow  # 60 generated requests per operation against a live API process
def test_no_server_error_on_any_operation(live_api):
    # Driven by hand: schemathesis's pytest plugin does not load under this pytest version.
    url, key = live_api
    api_schema = schemathesis.openapi.from_url(f"{url}/openapi.json")
    operations = [result.ok() for result in api_schema.get_all_operations()]
    assert len(operations) >= 7
    for operation in operations:

        @given(case=operation.as_strategy())
        @settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        def call(case):
            case.call_and_validate(base_url=url, headers={"X-API-Key": key}, checks=[not_a_server_error])

        call()
