"""independent annealing runs per calibration, and job kinds

Revision ID: 0003
Revises: 0002
"""
import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('kind', sa.String(length=16), nullable=False, server_default='calibration'))
        batch_op.add_column(sa.Column('runs', sa.JSON(), nullable=False, server_default='[]'))
        batch_op.add_column(sa.Column('accepted_points', sa.Integer(), nullable=False, server_default='0'))
    op.execute("UPDATE calibrations SET accepted_points = "
               "(SELECT count(*) FROM accepted_points WHERE accepted_points.calibration_id = calibrations.id)")
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('run', sa.Integer(), nullable=False, server_default='0'))
        batch_op.add_column(sa.Column('run_index', sa.Integer(), nullable=False, server_default='0'))
    # Before this revision a calibration was one run: its order is the run's order.
    op.execute("UPDATE evaluations SET run_index = \"index\"")
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.create_unique_constraint('uq_evaluations_run_index', ['calibration_id', 'run', 'run_index'])
    with op.batch_alter_table('accepted_points', schema=None) as batch_op:
        batch_op.add_column(sa.Column('run', sa.Integer(), nullable=False, server_default='0'))


def downgrade() -> None:
    with op.batch_alter_table('accepted_points', schema=None) as batch_op:
        batch_op.drop_column('run')
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.drop_constraint('uq_evaluations_run_index', type_='unique')
        batch_op.drop_column('run_index')
        batch_op.drop_column('run')
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.drop_column('accepted_points')
        batch_op.drop_column('runs')
        batch_op.drop_column('kind')
