"""Every route needs a valid key, and a team never sees another team's calibration."""

import pytest
from sqlalchemy import select

from demcal.storage.models import ApiKey
from tests.fakes import FakeSimulator
from tests.worker.test_runner import run_next, submit

ROUTES = [
    ("get", "/calibrations/{id}"),
    ("get", "/calibrations/{id}/evaluations"),
    ("get", "/calibrations/{id}/accepted"),
    ("get", "/calibrations/{id}/best"),
    ("post", "/calibrations/{id}/cancel"),
    ("post", "/calibrations/{id}/noise-floor"),
    ("get", "/calibrations/{id}/plots/r2.png"),
    ("get", "/calibrations/{id}/plots/curves.svg"),
    ("get", "/calibrations/{id}/evaluations.csv"),
    ("get", "/calibrations/{id}/accepted.csv"),
    ("get", "/calibrations/{id}/best/curves.csv"),
    ("get", "/calibrations/{id}/export"),
    ("get", "/calibrations/{id}/events"),
]


@pytest.fixture
def finished_calibration(client, sessions, valid_request):
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    return calibration_id


@pytest.mark.parametrize("method, route", ROUTES + [("get", "/calibrations"), ("post", "/calibrations")])
@pytest.mark.parametrize("key", [None, "", "dmc_000000000000_forged", "not-a-key"])
def test_without_a_valid_key_every_route_is_401(client, finished_calibration, valid_request, method, route, key):
    headers = {"X-API-Key": key} if key is not None else {}
    client.headers.pop("X-API-Key")
    kwargs = {"json": valid_request} if route == "/calibrations" and method == "post" else {}
    response = client.request(method, route.format(id=finished_calibration), headers=headers, **kwargs)
    assert response.status_code == 401
    assert "API key" in response.json()["detail"]


@pytest.mark.parametrize("method, route", ROUTES)
def test_another_teams_calibration_is_404_as_if_absent(client, api_keys, finished_calibration, method, route):
    url = route.format(id=finished_calibration)
    own = client.request(method, url)
    assert own.status_code in (200, 202, 409)
    other = client.request(method, url, headers={"X-API-Key": api_keys["lab-b"]})
    assert other.status_code == 404
    assert other.json() == {"detail": f"calibration {finished_calibration} not found"}


def test_lists_hold_only_the_teams_own_calibrations(client, api_keys, valid_request):
    own = submit(client, valid_request)
    response = client.post("/calibrations", json=valid_request, headers={"X-API-Key": api_keys["lab-b"]})
    other = response.json()["id"]
    assert [c["id"] for c in client.get("/calibrations").json()["items"]] == [own]
    listed_by_b = client.get("/calibrations", headers={"X-API-Key": api_keys["lab-b"]}).json()
    assert [c["id"] for c in listed_by_b["items"]] == [other] and listed_by_b["total"] == 1


# Revoked keys: tests/service/test_key_cache.py (they work for at most DEMCAL_API_KEY_CACHE_S after).


def test_keys_are_stored_only_as_hashes(sessions, api_keys):
    with sessions() as session:
        stored = [(k.prefix, k.key_sha256) for k in session.scalars(select(ApiKey))]
    for key in api_keys.values():
        assert all(key not in value for row in stored for value in row)
