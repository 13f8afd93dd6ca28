"""Submissions, plots and event streams are limited per key; the limit answers 429 with Retry-After."""

import pytest
from fastapi.testclient import TestClient

from demcal.service.main import create_app
from demcal.service.ratelimit import RateLimiter
from demcal.settings import Settings


def test_the_window_slides():
    now = [0.0]
    limiter = RateLimiter(clock=lambda: now[0])
    assert [limiter.retry_after("key", "plots", 2) for _ in range(2)] == [None, None]
    assert limiter.retry_after("key", "plots", 2) == pytest.approx(60.0)
    assert limiter.retry_after("other key", "plots", 2) is None  # per key
    assert limiter.retry_after("key", "submissions", 2) is None  # per kind
    now[0] = 30.0
    assert limiter.retry_after("key", "plots", 2) == pytest.approx(30.0)
    now[0] = 60.0
    assert limiter.retry_after("key", "plots", 2) is None


@pytest.fixture
def limited(database_url, tmp_path, api_keys):
    settings = Settings(database_url=database_url, work_dir=tmp_path / "work", packing_cache_dir=tmp_path / "packings",
                        rate_limit_submissions_per_minute=2, rate_limit_plots_per_minute=1)
    with TestClient(create_app(settings)) as client:
        yield client


def test_a_key_over_its_limit_gets_429_and_others_do_not(limited, api_keys, valid_request):
    lab_a, lab_b = ({"X-API-Key": api_keys[team]} for team in ("lab-a", "lab-b"))
    assert [limited.post("/calibrations", json=valid_request, headers=lab_a).status_code for _ in range(2)] == [202] * 2
    refused = limited.post("/calibrations", json=valid_request, headers=lab_a)
    assert refused.status_code == 429 and 1 <= int(refused.headers["retry-after"]) <= 60
    assert "DEMCAL_RATE_LIMIT_SUBMISSIONS_PER_MINUTE" in refused.json()["detail"]
    # Invalid submissions count too (they cost the API the parsing), and reading is not limited.
    assert limited.post("/calibrations", json={}, headers=lab_b).status_code == 422
    assert limited.post("/calibrations", json=valid_request, headers=lab_b).status_code == 202
    assert limited.get("/calibrations/1", headers=lab_a).status_code == 200
    assert limited.get("/calibrations/1/plots/r2.svg", headers=lab_a).status_code == 200
    assert limited.get("/calibrations/1/plots/r2.svg", headers=lab_a).status_code == 429
    assert limited.get("/calibrations/1/plots/r2.svg", headers={}).status_code == 401  # no key: no counting
