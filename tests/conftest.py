import shutil
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from demcal.parameters import complete_microparameters
from demcal.service.main import create_app
from demcal.settings import Settings
from demcal.storage.database import (
    create_database_engine,
    create_session_factory,
    upgrade_database,
)
from demcal.storage.keys import create_key
from demcal.worker.simulator import YadeSimulator
from devtools.postgres import PostgresServer
from tests.fakes import analytic_curves
from tests.samples import PIPELINE_SAMPLE

# Tests of these folders that use a database run on SQLite and on a real PostgreSQL server. The PostgreSQL variant
# is marked `postgresql` and `slow`: the fast subset runs each such test once, on SQLite; the full suite runs both.
BOTH_DATABASES_IN = {"storage", "service", "worker"}
POSTGRESQL = pytest.param("postgresql", marks=(pytest.mark.postgresql, pytest.mark.slow))


def pytest_generate_tests(metafunc):
    if "database_backend" in metafunc.fixturenames:
        backends = ["sqlite", POSTGRESQL] if metafunc.definition.path.parent.name in BOTH_DATABASES_IN \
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


# Running the nine migrations takes 1.5-2.2 s a database; copying a migrated one takes milliseconds. So each session
# migrates one template per backend for real and every test gets a copy of it. The migrations themselves are
# tested in tests/storage/test_migrations.py, which migrates its own databases.


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory) -> Path:
    """A SQLite file migrated to head once per session; tests copy it and never open it."""
    path = tmp_path_factory.mktemp("sqlite-template") / "demcal.db"
    url = f"sqlite:///{path}"
    create_database_engine(url).dispose()
    upgrade_database(url)
    # Every connection is closed, so WAL has been checkpointed into the file: the one file is the whole database.
    assert not path.with_name(path.name + "-wal").exists()
    return path


@pytest.fixture(scope="session")
def postgres_template(postgres_server) -> str:
    """The name of a database on the session's server migrated to head once; tests copy it and never open it."""
    name = "demcal_template"
    # upgrade_database disposes of its engine: no connection to the template stays open.
    upgrade_database(postgres_server.create_database(name))
    return name


@pytest.fixture
def database_url(tmp_path, database_backend, request):
    """A migrated, empty database of the test's own: a SQLite file under tmp_path, or a database on the session's
    server, each a copy of the session's template."""
    if database_backend == "postgresql":
        return request.getfixturevalue("postgres_server").new_database_url(
            template=request.getfixturevalue("postgres_template"))
    path = tmp_path / "demcal.db"
    shutil.copyfile(request.getfixturevalue("sqlite_template"), path)
    return f"sqlite:///{path}"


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
    """Real Yade curves of the pipeline's sample with Table 3.2's microparameters, by σ3 (MPa; 0 is unconfined)."""
    simulator = YadeSimulator(PIPELINE_SAMPLE, work_dir=packing_cache / "work", packing_cache_dir=packing_cache)
    tests = {}
    for outcome in simulator(complete_microparameters({}), [0.0, 1.0, 5.0]):
        assert outcome.failure is None, outcome.log_tail
        tests[outcome.confining_pressure_mpa] = {
            "confining_pressure_mpa": outcome.confining_pressure_mpa, **outcome.curves.to_lists()
        }
    return tests
