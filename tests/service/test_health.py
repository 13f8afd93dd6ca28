"""/health says which database the API uses, that it answers, and the executor its settings name."""

from fastapi.testclient import TestClient

from demcal.service.main import create_app
from demcal.settings import Settings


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
