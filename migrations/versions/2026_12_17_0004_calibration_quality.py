"""Calibrations keep their verdict (quality: verdict, reasons, checks) and their stored contact sheet.

Revision ID: 0004
Revises: 0003
Created: 2026-12-17
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0004'
down_revision: str | None = '0003'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column('calibrations', sa.Column('quality', sa.JSON(), nullable=True))
    op.add_column('calibrations', sa.Column('overview_key', sa.String(length=80), nullable=True))
    op.create_index(op.f('ix_calibrations_overview_key'), 'calibrations', ['overview_key'])


def downgrade() -> None:
    op.drop_index(op.f('ix_calibrations_overview_key'), table_name='calibrations')
    op.drop_column('calibrations', 'overview_key')
    op.drop_column('calibrations', 'quality')
