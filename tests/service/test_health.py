"""/health says which database the API uses, that it answers, and the executor its settings name."""

from fastapi.testclient import TestClient
from sqlalchemy import create_engine

from demcal.service.main import create_app
from demcal.settings import Settings
from demcal.storage.database import create_session_factory


def test_health_names_the_database_without_its_password(client, database_url):
    body = client.get("/health").json()
    assert body["status"] == "ok"
    assert body["database"]["backend"] == database_url.split("+")[0].split(":")[0]
    assert body["database"]["url"].split("@")[-1] == database_url.split("@")[-1]


def test_health_names_the_executor_the_settings_give(client, database_url, tmp_path, api_keys):
    assert client.get("/health").json()["executor"] == {"kind": "local", "max_parallel_simulations": 2}
    settings = Settings(database_url=database_url, work_dir=tmp_path / "work", dask_scheduler="tcp://dask.invalid:8786")
    with TestClient(create_app(settings)) as dask_client:
        assert dask_client.get("/health").json()["executor"] == {"kind": "dask", "scheduler": "tcp://dask.invalid:8786"}


def test_while_the_database_is_unavailable_every_route_answers_503_with_retry_after(client, api_keys, tmp_path):
    """As during a restart of PostgreSQL (bench/soak.py): 503, not a 500, for a key the cache holds and one it
    does not."""
    assert client.get("/calibrations").status_code == 200  # lab-a's key is in the cache now
    unreachable = create_engine(f"sqlite:///{tmp_path / 'no such folder' / 'demcal.db'}")
    client.app.state.sessions = create_session_factory(unreachable)
    for response in (client.get("/calibrations/1"), client.get("/calibrations"),
                     client.get("/calibrations", headers={"X-API-Key": api_keys["lab-b"]})):
        assert response.status_code == 503, response.text
        assert response.headers["Retry-After"] == "5" and "database" in response.json()["detail"]
    health = client.get("/health")
    assert health.status_code == 503 and health.json()["status"] == "database unreachable"
    unreachable.dispose()
