"""Status polls are conditional: an unchanged calibration answers 304 with no body."""

from tests.fakes import FakeSimulator
from tests.worker.test_runner import run_next, submit


def test_an_unchanged_calibration_answers_304_and_a_stored_evaluation_changes_its_etag(client, sessions,
                                                                                       valid_request):
    calibration_id = submit(client, valid_request)
    routes = [f"/calibrations/{calibration_id}", f"/calibrations/{calibration_id}/evaluations?limit=20"]
    tags = {}
    for route in routes:
        first = client.get(route)
        assert first.status_code == 200 and first.headers["ETag"].startswith('W/"')
        tags[route] = first.headers["ETag"]
        again = client.get(route, headers={"If-None-Match": tags[route]})
        assert again.status_code == 304 and again.content == b"" and again.headers["ETag"] == tags[route]
        # Any of several tags matches; a stale one does not.
        assert client.get(route, headers={"If-None-Match": f'W/"stale", {tags[route]}'}).status_code == 304
        assert client.get(route, headers={"If-None-Match": 'W/"stale"'}).status_code == 200
    run_next(sessions, FakeSimulator())
    for route in routes:
        changed = client.get(route, headers={"If-None-Match": tags[route]})
        assert changed.status_code == 200 and changed.headers["ETag"] != tags[route]
    assert client.get(routes[0]).json()["evaluations_done"] == 3


def test_another_teams_calibration_is_404_whatever_the_etag(client, valid_request, api_keys):
    calibration_id = submit(client, valid_request)
    tag = client.get(f"/calibrations/{calibration_id}").headers["ETag"]
    other_team = {"X-API-Key": api_keys["lab-b"], "If-None-Match": tag}
    assert client.get(f"/calibrations/{calibration_id}", headers=other_team).status_code == 404
