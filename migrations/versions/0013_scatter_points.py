"""The bayesian method gains `scatter_points` and `scatter_packings`: its design's first points run on several
packings to measure the scatter between specimens; the bayesian jobs stored before ran without them and keep
running so (scatter_points 0), so that they resume by replay exactly

Revision ID: 0013
Revises: 0012
"""
import sqlalchemy as sa
from alembic import op

revision = '0013'
down_revision = '0012'
branch_labels = None
depends_on = None

BEFORE = {"scatter_points": 0, "scatter_packings": 3}
KEYS = tuple(BEFORE)


def _rewrite(change) -> None:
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


def upgrade() -> None:
    _rewrite(lambda settings: {**BEFORE, **settings})


def downgrade() -> None:
    # Revision 0012's models forbid the keys: a job that measured the scatter is replayed without it (its first
    # points then count as one-packing points), the closest that code can run.
    _rewrite(lambda settings: {key: value for key, value in settings.items() if key not in KEYS})
