"""Evaluations stopped early: the bound their optimizer was told, and every evaluation's simulation CPU

Revision ID: 0007
Revises: 0006
"""
import sqlalchemy as sa
from alembic import op

revision = '0007'
down_revision = '0006'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Rows from before this revision ran every simulation to its end, and their CPU was not measured.
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('objective_lower_bound', sa.Float(), nullable=True))
        batch_op.add_column(sa.Column('cpu_seconds', sa.Float(), nullable=True))
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('stopped_early_evaluations', sa.Integer(), nullable=False, server_default='0'))
        batch_op.add_column(sa.Column('simulation_cpu_seconds', sa.Float(), nullable=False, server_default='0'))


def downgrade() -> None:
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.drop_column('simulation_cpu_seconds')
        batch_op.drop_column('stopped_early_evaluations')
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.drop_column('cpu_seconds')
        batch_op.drop_column('objective_lower_bound')
