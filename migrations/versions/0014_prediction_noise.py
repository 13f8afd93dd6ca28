"""Sensitivity requests gain `peak_noise_share`: a prediction's specimen noise, from its calibration's measured
packing scatter, which widens the prediction's band; the requests stored before have none

Revision ID: 0014
Revises: 0013
"""
import sqlalchemy as sa
from alembic import op

revision = '0014'
down_revision = '0013'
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
    _rewrite(lambda request: {**request, "peak_noise_share": request.get("peak_noise_share")})


def downgrade() -> None:
    # Revision 0013's models forbid the key: a prediction loses its band, and keeps its draws' range.
    _rewrite(lambda request: {key: value for key, value in request.items() if key != "peak_noise_share"})
