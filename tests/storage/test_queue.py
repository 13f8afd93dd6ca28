import threading
from datetime import timedelta

from sqlalchemy import select, update

from demcal.statuses import JobStatus
from demcal.storage.models import Job, Team, utcnow
from demcal.storage.queue import claim_next, release_lease, renew_lease


def add_calibrations(sessions, count):
    with sessions.begin() as session:
        for _ in range(count):
            session.add(Job(request={}, max_evaluations=1, warnings=[]))


def test_concurrent_claims_take_each_calibration_exactly_once(sessions):
    add_calibrations(sessions, 40)
    claims: dict[str, list[int]] = {f"worker-{i}": [] for i in range(4)}
    start = threading.Barrier(4)

    def claim_all(worker_id):
        start.wait()
        while (claimed := claim_next(sessions, worker_id, 60)) is not None:
            claims[worker_id].append(claimed)

    threads = [threading.Thread(target=claim_all, args=(w,)) for w in claims]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    taken = sorted(i for ids in claims.values() for i in ids)
    assert taken == list(range(1, 41))
    with sessions() as session:
        rows = session.scalars(select(Job)).all()
    assert all(r.status == JobStatus.RUNNING and r.started_at is not None for r in rows)
    assert all(r.id in claims[r.worker_id] for r in rows)


def test_oldest_first_and_an_expired_lease_is_taken_over(sessions):
    add_calibrations(sessions, 2)
    assert claim_next(sessions, "a", 60) == 1
    assert renew_lease(sessions, 1, "a", 60)
    assert claim_next(sessions, "b", 60) == 2
    assert claim_next(sessions, "b", 60) is None
    with sessions.begin() as session:
        session.execute(update(Job).where(Job.id == 1)
                        .values(lease_expires_at=utcnow() - timedelta(seconds=1)))
    assert claim_next(sessions, "b", 60) == 1
    assert not renew_lease(sessions, 1, "a", 60)  # "a" lost it


def test_released_lease_is_claimable_at_once(sessions):
    add_calibrations(sessions, 1)
    assert claim_next(sessions, "a", 600) == 1
    release_lease(sessions, 1, "a")
    assert claim_next(sessions, "b", 600) == 1


def test_teams_are_served_in_turn_not_oldest_first(sessions):
    with sessions.begin() as session:
        team_a, team_b = Team(name="a"), Team(name="b")
        session.add_all([team_a, team_b])
        session.flush()
        for team in (team_a, team_a, team_a, team_b):
            session.add(Job(team_id=team.id, status="queued", request={}, max_evaluations=1,
                                    warnings=[], runs=[]))
    assert claim_next(sessions, "w1", 60) == 1  # team a's oldest
    assert claim_next(sessions, "w2", 60) == 4  # team b has nothing running: its job goes before a's backlog
    assert claim_next(sessions, "w3", 60) == 2
