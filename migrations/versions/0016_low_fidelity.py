"""The bayesian method gains a cheap fidelity (`low_fidelity_scale`, `low_fidelity_points`): the bayesian jobs stored
before ran on one sample and keep doing so (low_fidelity_scale null), so that they resume by replay exactly

Revision ID: 0016
Revises: 0015
"""
from demcal.migrations.bayesian_jobs import rewrite_bayesian_settings

revision = '0016'
down_revision = '0015'
branch_labels = None
depends_on = None

BEFORE = {"low_fidelity_scale": None, "low_fidelity_points": 24}
KEYS = tuple(BEFORE)


def upgrade() -> None:
    rewrite_bayesian_settings(lambda settings: {**BEFORE, **settings})


def downgrade() -> None:
    # Revision 0015's models forbid the keys. A job that ran a cheap fidelity cannot be replayed by that code (its
    # first points ran on another sample): resumed there, it ends "could not resume", its evaluations kept.
    rewrite_bayesian_settings(lambda settings: {key: value for key, value in settings.items() if key not in KEYS})
