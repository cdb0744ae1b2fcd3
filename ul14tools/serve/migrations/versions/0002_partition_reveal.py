"""The public/private partition and reveal: each phase's public fraction, the digest of its
partition and when it was revealed; each result on the public and on the private part.

Revision ID: 0002
Revises: 0001
"""
import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("phase") as phase:
        phase.add_column(sa.Column("public_fraction", sa.Float(), nullable=False, server_default="0.5"))
        phase.add_column(sa.Column("partition_digest", sa.String(64), nullable=True))
        phase.add_column(sa.Column("revealed_at", sa.Float(), nullable=True))
    with op.batch_alter_table("result") as result:
        result.add_column(sa.Column("public_json", sa.Text(), nullable=True))
        result.add_column(sa.Column("public_rds", sa.Float(), nullable=True))
        result.add_column(sa.Column("private_json", sa.Text(), nullable=True))
        result.add_column(sa.Column("private_rds", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("result") as result:
        for column in ("private_rds", "private_json", "public_rds", "public_json"):
            result.drop_column(column)
    with op.batch_alter_table("phase") as phase:
        for column in ("revealed_at", "partition_digest", "public_fraction"):
            phase.drop_column(column)
