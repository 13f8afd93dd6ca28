"""What a list page, a status poll and an evaluation page cost when the jobs hold large lab data.

    .venv/bin/python bench/list_route.py [--jobs 20] [--tests 3] [--points 20000] [--evaluations 100] [--repeats 5]

Fills a fresh SQLite file with `--jobs` calibrations of one team, each holding `--tests` lab tests of `--points`
points (MAX_POINTS_PER_TEST is 20,000), the last one with `--evaluations` evaluations whose simulated curves have
a tenth as many (a Yade run records some thousands), then times in-process (Starlette's TestClient, no network)
`GET /calibrations?page_size=100`, `GET /calibrations/{id}` and `GET /calibrations/{id}/evaluations?limit=100`,
median of `--repeats`. Prints one Markdown row.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import select

from demcal.service.main import create_app
from demcal.service.schemas import CalibrationRequest
from demcal.settings import Settings
from demcal.storage import jobs as stored_jobs
from demcal.storage.database import create_database_engine, create_session_factory, upgrade_database
from demcal.storage.keys import create_key
from demcal.storage.models import Evaluation, Team


def large_request(tests: int, points: int) -> dict:
    strain = np.linspace(0.0, 0.006, points)
    curves = []
    for index in range(tests):
        stress = 19_000.0 * strain * np.exp(-strain / (0.004 + 0.0002 * index))
        curves.append({"confining_pressure_mpa": float(index + 1), "axial_strain": strain.tolist(),
                       "deviatoric_stress_mpa": stress.tolist(),
                       "volumetric_strain": (0.3 * strain - 40.0 * strain**2).tolist()})
    return CalibrationRequest.model_validate({
        "name": "large lab data", "tests": curves, "sample": {"preset": "tiny"},
        "parameters": {"em_gpa": {"lower": 5, "upper": 120}, "phi_b_deg": {"lower": 10, "upper": 50}},
    }).to_stored()


def evaluation(job_id: int, index: int, tests: list[dict]) -> Evaluation:
    """A successful evaluation whose simulated curves are every tenth point of the lab's."""
    results = [{"confining_pressure_mpa": t["confining_pressure_mpa"], "r2": 0.01, "r2_deviatoric_stress": 0.01,
                "r2_volumetric_strain": 0.01, "status": "succeeded", "failure_reason": None, "duration_s": 1.0,
                "diagnostics": {}, "log_tail": None} for t in tests]
    curves = [{k: v[::10] for k, v in t.items() if k != "confining_pressure_mpa"} for t in tests]
    return Evaluation(job_id=job_id, index=index, run=0, run_index=index, parameters={"em_gpa": 20.0},
                      microparameters={"em_gpa": 20.0}, r2=0.01, status="succeeded", tests=results,
                      simulated_curves=curves, duration_s=1.0)


def timed(client: TestClient, path: str, repeats: int) -> float:
    durations = []
    for _ in range(repeats):
        start = time.perf_counter()
        response = client.get(path)
        durations.append(time.perf_counter() - start)
        response.raise_for_status()
    return statistics.median(durations)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=20)
    parser.add_argument("--tests", type=int, default=3)
    parser.add_argument("--points", type=int, default=20_000)
    parser.add_argument("--evaluations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    arguments = parser.parse_args()
    directory = Path(tempfile.mkdtemp(prefix="demcal-list-bench-"))
    url = f"sqlite:///{directory / 'demcal.db'}"
    create_database_engine(url).dispose()
    upgrade_database(url)
    sessions = create_session_factory(create_database_engine(url))
    request = large_request(arguments.tests, arguments.points)
    with sessions.begin() as session:
        key = create_key(session, "lab-a")
    with sessions() as session:
        team_id = session.scalars(select(Team.id).where(Team.name == "lab-a")).one()
        for _ in range(arguments.jobs):
            last = stored_jobs.add_job(session, team_id, "calibration", request, 10).id
        session.add_all(evaluation(last, index, request["tests"]) for index in range(arguments.evaluations))
        session.commit()
    size_mb = (directory / "demcal.db").stat().st_size / 1e6
    settings = Settings(database_url=url, work_dir=directory / "work", packing_cache_dir=directory / "packings")
    with TestClient(create_app(settings), headers={"X-API-Key": key}) as client:
        listed = timed(client, "/calibrations?page_size=100", arguments.repeats)
        polled = timed(client, f"/calibrations/{last}", arguments.repeats)
        paged = timed(client, f"/calibrations/{last}/evaluations?limit=100", arguments.repeats)
    print(f"| {arguments.jobs} jobs × {arguments.tests} tests × {arguments.points:,} points, {arguments.evaluations} "
          f"evaluations ({size_mb:.0f} MB) | {1000 * listed:.0f} ms | {1000 * polled:.0f} ms | {1000 * paged:.0f} ms |")


if __name__ == "__main__":
    main()
