"""Running jobs show their simulations in flight: the jobs gain `simulations_in_flight`, written by the worker at
each lease renewal (null for the jobs stored before, none of which runs during a migration)

Revision ID: 0017
Revises: 0016
"""
import sqlalchemy as sa
from alembic import op

revision = '0017'
down_revision = '0016'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('simulations_in_flight', sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.drop_column('simulations_in_flight')
