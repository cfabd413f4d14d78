"""user names unique without regard to case

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17 09:00:00.000000

A unique index on lower(username): "Ann" and "ann" can no longer be two accounts. Expression indexes work
on SQLite (3.9 and later) and PostgreSQL alike. User names are ASCII (the API's pattern), so SQLite's
lower(), which folds ASCII letters only, agrees with PostgreSQL's and Python's.
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0002'
down_revision: str | None = '0001'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    clashes = op.get_bind().execute(sa.text(
        "SELECT lower(username), count(*) FROM users GROUP BY lower(username) HAVING count(*) > 1")).all()
    if clashes:
        names = ", ".join(f"{name!r} ({n} accounts)" for name, n in clashes)
        raise RuntimeError(f"user names that differ only in case cannot stay separate accounts: {names}. "
                           "Rename or delete all but one of each in the users table, then run "
                           "`fesdash db upgrade` again.")
    with op.batch_alter_table('users', schema=None) as batch_op:
        batch_op.create_index('uq_users_username_lower', [sa.text('lower(username)')], unique=True)


def downgrade() -> None:
    with op.batch_alter_table('users', schema=None) as batch_op:
        batch_op.drop_index('uq_users_username_lower')
