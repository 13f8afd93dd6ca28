"""The bayesian method gains `scatter_points` and `scatter_packings`: its design's first points run on several
packings to measure the scatter between specimens; the bayesian jobs stored before ran without them and keep
running so (scatter_points 0), so that they resume by replay exactly

Revision ID: 0013
Revises: 0012
"""
from demcal.migrations.bayesian_jobs import rewrite_bayesian_settings

revision = '0013'
down_revision = '0012'
branch_labels = None
depends_on = None

BEFORE = {"scatter_points": 0, "scatter_packings": 3}
KEYS = tuple(BEFORE)


def upgrade() -> None:
    rewrite_bayesian_settings(lambda settings: {**BEFORE, **settings})


def downgrade() -> None:
    # Revision 0012's models forbid the keys: a job that measured the scatter is replayed without it (its first
    # points then count as one-packing points), the closest that code can run.
    rewrite_bayesian_settings(lambda settings: {key: value for key, value in settings.items() if key not in KEYS})
