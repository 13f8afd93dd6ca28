import pytest
from fastapi.testclient import TestClient

from demcal.parameters import complete_microparameters
from demcal.presets import SAMPLE_PRESETS
from demcal.service.main import create_app
from demcal.settings import Settings
from demcal.storage.database import (
    create_database_engine,
    create_session_factory,
    upgrade_database,
)
from demcal.storage.keys import create_key
from demcal.worker.simulator import YadeSimulator
from tests.fakes import analytic_curves
from tests.postgres import PostgresServer

# Tests of these folders that use a database run on SQLite and on a real PostgreSQL server.
BOTH_DATABASES_IN = {"storage", "service", "worker"}


def pytest_generate_tests(metafunc):
    if "database_backend" in metafunc.fixturenames:
        backends = ["sqlite", "postgresql"] if metafunc.definition.path.parent.name in BOTH_DATABASES_IN \
            else ["sqlite"]
        metafunc.parametrize("database_backend", backends, indirect=True)


@pytest.fixture
def database_backend(request):
    return request.param


@pytest.fixture(scope="session")
def postgres_server():
    server = PostgresServer()
    yield server
    server.stop()


@pytest.fixture
def database_url(tmp_path, database_backend, request):
    """A migrated, empty database: a SQLite file under tmp_path, or a fresh database on the session's server."""
    if database_backend == "postgresql":
        url = request.getfixturevalue("postgres_server").new_database_url()
    else:
        url = f"sqlite:///{tmp_path / 'demcal.db'}"
        create_database_engine(url).dispose()
    upgrade_database(url)
    return url


@pytest.fixture
def sessions(database_url):
    engine = create_database_engine(database_url)
    yield create_session_factory(engine)
    engine.dispose()


@pytest.fixture
def api_keys(sessions):
    """A key for each of two teams."""
    with sessions.begin() as session:
        return {"lab-a": create_key(session, "lab-a"), "lab-b": create_key(session, "lab-b")}


@pytest.fixture
def client(database_url, tmp_path, api_keys):
    """An HTTP client of team lab-a."""
    settings = Settings(database_url=database_url, work_dir=tmp_path / "work", packing_cache_dir=tmp_path / "packings")
    with TestClient(create_app(settings), headers={"X-API-Key": api_keys["lab-a"]}) as test_client:
        yield test_client


def lab_test_json(confining_pressure_mpa=5.0):
    """The fake's curves at Table 3.2, ending where Yade's stop rule would (below 90 % of the peak after it), so
    that a plain submission draws no warning."""
    curves = analytic_curves(complete_microparameters({}), confining_pressure_mpa).to_lists()
    stress = curves["deviatoric_stress_mpa"]
    peak = stress.index(max(stress))
    end = next((i for i in range(peak, len(stress)) if stress[i] < 0.9 * stress[peak]), len(stress))
    return {"confining_pressure_mpa": confining_pressure_mpa, **{k: v[:end] for k, v in curves.items()}}


@pytest.fixture
def valid_request():
    return {
        "tests": [lab_test_json(1.0), lab_test_json(5.0)],
        "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9}, "phi_b_deg": {"lower": 10, "upper": 50}},
        "optimizer": {"max_evaluations": 3},
        "sample": {"preset": "tiny"},
    }


@pytest.fixture(scope="session")
def packing_cache(tmp_path_factory):
    """One packing cache for every Yade test: each sample is packed once per session."""
    return tmp_path_factory.mktemp("packings")


@pytest.fixture(scope="session")
def synthetic_lab_tests(packing_cache):
    """Real Yade curves at the tiny preset with Table 3.2's microparameters, by σ3 (MPa; 0 is unconfined)."""
    simulator = YadeSimulator(SAMPLE_PRESETS["tiny"], work_dir=packing_cache / "work", packing_cache_dir=packing_cache)
    tests = {}
    for outcome in simulator(complete_microparameters({}), [0.0, 1.0, 5.0]):
        assert outcome.failure is None, outcome.log_tail
        tests[outcome.confining_pressure_mpa] = {
            "confining_pressure_mpa": outcome.confining_pressure_mpa, **outcome.curves.to_lists()
        }
    return tests
