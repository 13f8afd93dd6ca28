"""/health says which database the API uses, that it answers, and which Dask scheduler the workers use."""


def test_health_names_the_database_without_its_password(client, database_url):
    body = client.get("/health").json()
    assert body["status"] == "ok"
    assert body["database"]["backend"] == database_url.split("+")[0].split(":")[0]
    assert body["database"]["url"].split("@")[-1] == database_url.split("@")[-1]
    assert body["executor"] == {"dask_scheduler": None}  # local Yade processes


def test_health_names_the_dask_scheduler_the_workers_use(database_url, tmp_path):
    from fastapi.testclient import TestClient

    from demcal.settings import Settings
    from service.main import create_app

    settings = Settings(database_url=database_url, work_dir=tmp_path / "work", dask_scheduler="tcp://10.1.2.3:8786")
    with TestClient(create_app(settings)) as client:
        assert client.get("/health").json()["executor"] == {"dask_scheduler": "tcp://10.1.2.3:8786"}
