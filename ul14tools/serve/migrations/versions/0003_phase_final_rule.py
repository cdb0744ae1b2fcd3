"""Phases edited after init (``ul14 serve phase add|set``) and the final submission rule: each
phase's rule of which submission counts, and each submission's time of being chosen final.

Revision ID: 0003
Revises: 0002
"""
import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("phase") as phase:
        phase.add_column(sa.Column("final_rule", sa.String(16), nullable=False, server_default="best-public"))
    with op.batch_alter_table("submission") as submission:
        submission.add_column(sa.Column("chosen_at", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("submission") as submission:
        submission.drop_column("chosen_at")
    with op.batch_alter_table("phase") as phase:
        phase.drop_column("final_rule")
