"""Calibrations keep the camera's field of view they used (given or detected).

Revision ID: 0005
Revises: 0004
Created: 2026-12-17
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0005'
down_revision: str | None = '0004'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column('calibrations', sa.Column('field_of_view', sa.JSON(), nullable=True))


def downgrade() -> None:
    op.drop_column('calibrations', 'field_of_view')
