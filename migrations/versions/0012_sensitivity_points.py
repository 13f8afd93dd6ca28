"""Sensitivity requests gain `points`: microparameter points evaluated as given (a calibration's posterior draws,
for the prediction of lab tests it did not fit); the requests stored before have none

Revision ID: 0012
Revises: 0011
"""
import sqlalchemy as sa
from alembic import op

revision = '0012'
down_revision = '0011'
branch_labels = None
depends_on = None


def _rewrite(change) -> None:
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('kind', sa.String), sa.column('request', sa.JSON))
    connection = op.get_bind()
    # One request in memory at a time: a request holds up to 12 tests × 20,000 points.
    for job_id in connection.execute(sa.select(jobs.c.id).where(jobs.c.kind == 'sensitivity')).scalars().all():
        request = connection.execute(sa.select(jobs.c.request).where(jobs.c.id == job_id)).scalar_one()
        changed = change(request)
        if changed != request:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(request=changed))


def upgrade() -> None:
    _rewrite(lambda request: {**request, "points": request.get("points", [])})


def downgrade() -> None:
    # Revision 0011's models forbid the key: a prediction's points are dropped, and what is left of it (the base
    # point) is what that code can run.
    _rewrite(lambda request: {key: value for key, value in request.items() if key != "points"})
