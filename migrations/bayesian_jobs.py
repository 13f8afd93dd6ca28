"""What revisions 0013 and 0016 share: a change applied to every stored bayesian calibration's method settings.

Frozen with the revisions that use it: changing it changes what they did.
"""

from __future__ import annotations

from typing import Callable

import sqlalchemy as sa
from alembic import op


def rewrite_bayesian_settings(change: Callable[[dict], dict]) -> None:
    """`change` applied to each bayesian calibration's `optimizer` and to each of its recorded runs'
    `method_settings`; other jobs are left as they are."""
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('kind', sa.String), sa.column('request', sa.JSON),
                    sa.column('runs', sa.JSON))
    connection = op.get_bind()
    # One request in memory at a time: a request holds up to 12 tests × 20,000 points.
    for job_id in connection.execute(sa.select(jobs.c.id).where(jobs.c.kind == 'calibration')).scalars().all():
        request, runs = connection.execute(sa.select(jobs.c.request, jobs.c.runs).where(jobs.c.id == job_id)).one()
        optimizer = (request or {}).get("optimizer") or {}
        if optimizer.get("method") != "bayesian":
            continue
        new_request = {**request, "optimizer": change(optimizer)}
        new_runs = [{**run, "method_settings": change(run["method_settings"])} if run.get("method_settings")
                    else run for run in (runs or [])]
        if new_request != request or new_runs != runs:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(request=new_request, runs=new_runs))
