"""The API remembers key → team for `api_key_cache_s` (per process): a revoked key works at most that long after."""

from __future__ import annotations

from fastapi.testclient import TestClient

from demcal.service.keycache import KeyCache
from demcal.service.main import create_app
from demcal.settings import Settings
from demcal.storage.keys import key_digest, revoke_key
from demcal.storage.models import Team


class Clock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class Lookups:
    """A stand-in for the database: counts its reads; `valid` says which keys it knows."""

    def __init__(self, valid):
        self.valid, self.calls = dict(valid), []

    def __call__(self, key):
        self.calls.append(key)
        team_id = self.valid.get(key)
        return None if team_id is None else Team(id=team_id, name=f"team-{team_id}")


def test_a_valid_key_is_read_once_per_ttl_and_kept_only_as_its_digest():
    clock, lookups = Clock(), Lookups({"dmc_a_secret": 7})
    cache = KeyCache(5.0, clock)
    teams = [cache.team("dmc_a_secret", lookups) for _ in range(3)]
    assert [(t.id, t.name) for t in teams] == [(7, "team-7")] * 3 and len(lookups.calls) == 1
    assert len({id(t) for t in teams}) == 3  # a fresh object each time, shared by no two requests
    assert list(cache._entries) == [key_digest("dmc_a_secret")]
    assert all("dmc_a_secret" not in repr(entry) for entry in cache._entries.values())
    clock.now += 4.99
    cache.team("dmc_a_secret", lookups)
    assert len(lookups.calls) == 1
    clock.now += 0.01  # five seconds after the read: read again
    cache.team("dmc_a_secret", lookups)
    assert len(lookups.calls) == 2


def test_unknown_keys_are_not_remembered_and_zero_turns_the_cache_off():
    lookups = Lookups({"good": 1})
    cache = KeyCache(5.0, Clock())
    assert [cache.team("forged", lookups) for _ in range(2)] == [None, None]
    assert lookups.calls == ["forged", "forged"] and len(cache) == 0
    off = KeyCache(0.0, Clock())
    for _ in range(3):
        off.team("good", lookups)
    assert lookups.calls.count("good") == 3 and len(off) == 0


def test_the_cache_holds_at_most_max_entries_least_recently_used_first_out():
    lookups = Lookups({f"k{i}": i for i in range(4)})
    cache = KeyCache(5.0, Clock(), max_entries=2)
    for key in ("k0", "k1", "k0", "k2"):  # k1 is the least recently used when k2 comes
        cache.team(key, lookups)
    assert len(cache) == 2 and set(cache._entries) == {key_digest("k0"), key_digest("k2")}
    cache.team("k1", lookups)
    assert lookups.calls == ["k0", "k1", "k2", "k1"]


def api(database_url, tmp_path, clock, cache_s):
    settings = Settings(database_url=database_url, work_dir=tmp_path / "work", packing_cache_dir=tmp_path / "packings",
                        api_key_cache_s=cache_s)
    return TestClient(create_app(settings, clock=clock))


def revoke(sessions, key):
    with sessions.begin() as session:
        assert revoke_key(session, key.split("_")[1])


def test_a_revoked_key_works_until_the_ttl_then_is_refused(database_url, tmp_path, sessions, api_keys):
    clock = Clock()
    key, other = api_keys["lab-a"], api_keys["lab-b"]
    with api(database_url, tmp_path, clock, 5.0) as client:
        assert client.get("/calibrations", headers={"X-API-Key": key}).status_code == 200  # read and remembered
        clock.now += 2.0
        revoke(sessions, key)
        assert client.get("/calibrations", headers={"X-API-Key": key}).status_code == 200
        clock.now += 2.99  # 4.99 s after the key's check
        assert client.get("/calibrations", headers={"X-API-Key": key}).status_code == 200
        clock.now += 0.01
        refused = client.get("/calibrations", headers={"X-API-Key": key})
        assert refused.status_code == 401 and "revoked" in refused.json()["detail"]
        clock.now += 100.0  # a refused key is not remembered as valid again
        assert client.get("/calibrations", headers={"X-API-Key": key}).status_code == 401
        assert client.get("/calibrations", headers={"X-API-Key": other}).status_code == 200


def test_without_the_cache_a_revoked_key_is_refused_at_once(database_url, tmp_path, sessions, api_keys):
    with api(database_url, tmp_path, Clock(), 0.0) as client:
        assert client.get("/calibrations", headers={"X-API-Key": api_keys["lab-a"]}).status_code == 200
        revoke(sessions, api_keys["lab-a"])
        assert client.get("/calibrations", headers={"X-API-Key": api_keys["lab-a"]}).status_code == 401
