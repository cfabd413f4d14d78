"""trial and session ids are never reused; a trial the station refused is kept as 'refused'

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17 20:30:00.000000

SQLite reuses the highest rowid once its row is gone; with AUTOINCREMENT it never does (PostgreSQL's
sequences never do). A trial id that comes back would let samples of one trial land in another
(docs/safety.md, "No stimulation goes unrecorded"). SQLite can only declare AUTOINCREMENT when a table is
created, so both tables are rebuilt (batch mode, from the explicit definitions below, with their
constraints) with the foreign keys off for the copy (alembic/env.py), which keeps every row and every
reference as it was. The trials' status constraint admits 'refused'.
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0003'
down_revision: str | None = '0002'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD_STATUSES = "status IN ('running', 'completed', 'aborted', 'interrupted')"
NEW_STATUSES = "status IN ('running', 'completed', 'aborted', 'interrupted', 'refused')"


def _sessions(autoincrement: bool) -> sa.Table:
    return sa.Table(
        'clinical_sessions', sa.MetaData(),
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('participant_id', sa.Integer(), nullable=False),
        sa.Column('device', sa.String(length=16), nullable=False),
        sa.Column('virtual_participant', sa.JSON(), nullable=True),
        sa.Column('status', sa.String(length=16), nullable=False),
        sa.Column('checklist', sa.JSON(), nullable=True),
        sa.Column('checklist_confirmed_at', sa.DateTime(), nullable=True),
        sa.Column('limits', sa.JSON(), nullable=False),
        sa.Column('tolerated_max', sa.Float(), nullable=True),
        sa.Column('notes', sa.Text(), nullable=False),
        sa.Column('opened_by_id', sa.Integer(), nullable=True),
        sa.Column('created_at', sa.DateTime(), nullable=False),
        sa.Column('closed_at', sa.DateTime(), nullable=True),
        sa.CheckConstraint("device IN ('virtual', 'serial')", name='ck_clinical_sessions_device'),
        sa.CheckConstraint("status IN ('open', 'closed')", name='ck_clinical_sessions_status'),
        sa.ForeignKeyConstraint(['opened_by_id'], ['users.id'], name='fk_clinical_sessions_opened_by_id_users',
                                ondelete='SET NULL'),
        sa.ForeignKeyConstraint(['participant_id'], ['participants.id'],
                                name='fk_clinical_sessions_participant_id_participants', ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id', name='pk_clinical_sessions'),
        sa.Index('ix_clinical_sessions_participant_id', 'participant_id'),
        sqlite_autoincrement=autoincrement,
    )


def _trials(autoincrement: bool, statuses: str) -> sa.Table:
    return sa.Table(
        'trials', sa.MetaData(),
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('session_id', sa.Integer(), nullable=False),
        sa.Column('kind', sa.String(length=32), nullable=False),
        sa.Column('status', sa.String(length=16), nullable=False),
        sa.Column('parameters', sa.JSON(), nullable=False),
        sa.Column('model', sa.JSON(), nullable=True),
        sa.Column('metrics', sa.JSON(), nullable=True),
        sa.Column('result', sa.JSON(), nullable=True),
        sa.Column('reason', sa.Text(), nullable=True),
        sa.Column('notes', sa.Text(), nullable=False),
        sa.Column('pain_rating', sa.Integer(), nullable=True),
        sa.Column('sample_count', sa.Integer(), nullable=False),
        sa.Column('clamp_count', sa.Integer(), nullable=False),
        sa.Column('started_by_id', sa.Integer(), nullable=True),
        sa.Column('started_at', sa.DateTime(), nullable=False),
        sa.Column('ended_at', sa.DateTime(), nullable=True),
        sa.CheckConstraint("kind IN ('max_voltage_test', 'identification', 'tracking')", name='ck_trials_kind'),
        sa.CheckConstraint(statuses, name='ck_trials_status'),
        sa.CheckConstraint('pain_rating IS NULL OR (pain_rating >= 0 AND pain_rating <= 10)',
                           name='ck_trials_pain_rating'),
        sa.ForeignKeyConstraint(['session_id'], ['clinical_sessions.id'],
                                name='fk_trials_session_id_clinical_sessions', ondelete='CASCADE'),
        sa.ForeignKeyConstraint(['started_by_id'], ['users.id'], name='fk_trials_started_by_id_users',
                                ondelete='SET NULL'),
        sa.PrimaryKeyConstraint('id', name='pk_trials'),
        sa.Index('ix_trials_session_id', 'session_id'),
        sa.Index('ix_trials_status', 'status'),
        sqlite_autoincrement=autoincrement,
    )


def _rebuild(autoincrement: bool, statuses: str) -> None:
    if op.get_bind().dialect.name == 'sqlite':
        with op.batch_alter_table('clinical_sessions', copy_from=_sessions(autoincrement), recreate='always'):
            pass
        with op.batch_alter_table('trials', copy_from=_trials(autoincrement, statuses), recreate='always'):
            pass
        return
    # PostgreSQL: ids come from sequences, which never go back; only the constraint changes.
    op.drop_constraint(op.f('ck_trials_status'), 'trials', type_='check')
    op.create_check_constraint(op.f('ck_trials_status'), 'trials', statuses)


def upgrade() -> None:
    _rebuild(True, NEW_STATUSES)


def downgrade() -> None:
    op.execute("UPDATE trials SET status = 'aborted' WHERE status = 'refused'")
    _rebuild(False, OLD_STATUSES)
