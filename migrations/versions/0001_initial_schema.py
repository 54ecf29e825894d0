"""Initial schema: parts, markers, sessions, stations, captures, plans, scans, C-scans,
stitch results, twins, artifacts and jobs.

Revision ID: 0001
Revises:
Create Date: 2026-12-13 02:34:19.668864
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0001'
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('artifacts',
    sa.Column('digest', sa.String(length=64), nullable=False),
    sa.Column('size_bytes', sa.BigInteger(), nullable=False),
    sa.Column('media_type', sa.String(length=128), nullable=False),
    sa.Column('original_name', sa.String(length=255), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('digest', name=op.f('pk_artifacts'))
    )
    op.create_index(op.f('ix_artifacts_created_at'), 'artifacts', ['created_at'], unique=False)

    op.create_table('parts',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('description', sa.Text(), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_parts'))
    )
    op.create_index(op.f('ix_parts_created_at'), 'parts', ['created_at'], unique=False)
    op.create_index(op.f('ix_parts_name'), 'parts', ['name'], unique=False)

    op.create_table('inspection_sessions',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('operator', sa.String(length=128), nullable=True),
    sa.Column('notes', sa.Text(), nullable=True),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_inspection_sessions_part_id_parts'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_inspection_sessions'))
    )
    op.create_index(op.f('ix_inspection_sessions_part_id'), 'inspection_sessions', ['part_id'], unique=False)
    op.create_index(op.f('ix_inspection_sessions_started_at'), 'inspection_sessions', ['started_at'], unique=False)

    op.create_table('jobs',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('kind', sa.String(length=64), nullable=False),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('state', sa.Enum('queued', 'running', 'succeeded', 'failed', 'cancelled', name='job_state', native_enum=False, length=16), nullable=False),
    sa.Column('progress', sa.Float(), nullable=False),
    sa.Column('stage', sa.String(length=64), nullable=True),
    sa.Column('message', sa.Text(), nullable=True),
    sa.Column('attempts', sa.Integer(), nullable=False),
    sa.Column('max_attempts', sa.Integer(), nullable=False),
    sa.Column('timeout_s', sa.Float(), nullable=True),
    sa.Column('cancel_requested', sa.Boolean(), nullable=False),
    sa.Column('result', sa.JSON(), nullable=True),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('worker_id', sa.String(length=128), nullable=True),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('heartbeat_at', sa.DateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_jobs_part_id_parts'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_jobs'))
    )
    op.create_index(op.f('ix_jobs_created_at'), 'jobs', ['created_at'], unique=False)
    op.create_index(op.f('ix_jobs_kind'), 'jobs', ['kind'], unique=False)
    op.create_index(op.f('ix_jobs_part_id'), 'jobs', ['part_id'], unique=False)
    op.create_index(op.f('ix_jobs_state'), 'jobs', ['state'], unique=False)

    op.create_table('qr_markers',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('part_id', sa.String(length=32), nullable=False),
    sa.Column('payload', sa.String(length=512), nullable=False),
    sa.Column('label', sa.String(length=200), nullable=True),
    sa.Column('size_m', sa.Float(), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_qr_markers_part_id_parts'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_qr_markers')),
    sa.UniqueConstraint('payload', name=op.f('uq_qr_markers_payload'))
    )
    op.create_index(op.f('ix_qr_markers_part_id'), 'qr_markers', ['part_id'], unique=False)

    op.create_table('stations',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('session_id', sa.String(length=32), nullable=False),
    sa.Column('index', sa.Integer(), nullable=False),
    sa.Column('t_world_base', sa.JSON(), nullable=True),
    sa.Column('scene', sa.String(length=128), nullable=True),
    sa.Column('sim_station', sa.String(length=128), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['session_id'], ['inspection_sessions.id'], name=op.f('fk_stations_session_id_inspection_sessions'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_stations')),
    sa.UniqueConstraint('session_id', 'index', name=op.f('uq_stations_session_id'))
    )
    op.create_index(op.f('ix_stations_session_id'), 'stations', ['session_id'], unique=False)

    op.create_table('stitch_results',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('session_id', sa.String(length=32), nullable=False),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('job_id', sa.String(length=32), nullable=True),
    sa.Column('artifact_digest', sa.String(length=64), nullable=False),
    sa.Column('summary', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['artifact_digest'], ['artifacts.digest'], name=op.f('fk_stitch_results_artifact_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_stitch_results_job_id_jobs'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_stitch_results_part_id_parts'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['session_id'], ['inspection_sessions.id'], name=op.f('fk_stitch_results_session_id_inspection_sessions'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_stitch_results'))
    )
    op.create_index(op.f('ix_stitch_results_artifact_digest'), 'stitch_results', ['artifact_digest'], unique=False)
    op.create_index(op.f('ix_stitch_results_created_at'), 'stitch_results', ['created_at'], unique=False)
    op.create_index(op.f('ix_stitch_results_job_id'), 'stitch_results', ['job_id'], unique=False)
    op.create_index(op.f('ix_stitch_results_part_id'), 'stitch_results', ['part_id'], unique=False)
    op.create_index(op.f('ix_stitch_results_session_id'), 'stitch_results', ['session_id'], unique=False)

    op.create_table('captures',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('session_id', sa.String(length=32), nullable=True),
    sa.Column('station_id', sa.String(length=32), nullable=True),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('rgb_digest', sa.String(length=64), nullable=False),
    sa.Column('depth_digest', sa.String(length=64), nullable=True),
    sa.Column('depth_scale_m', sa.Float(), nullable=True),
    sa.Column('intrinsics', sa.JSON(), nullable=False),
    sa.Column('t_base_camera', sa.JSON(), nullable=True),
    sa.Column('t_base_flange', sa.JSON(), nullable=True),
    sa.Column('joint_positions', sa.JSON(), nullable=True),
    sa.Column('source', sa.Enum('upload', 'simulator', name='capture_source', native_enum=False, length=16), nullable=False),
    sa.Column('scene', sa.String(length=128), nullable=True),
    sa.Column('captured_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['depth_digest'], ['artifacts.digest'], name=op.f('fk_captures_depth_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_captures_part_id_parts'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['rgb_digest'], ['artifacts.digest'], name=op.f('fk_captures_rgb_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['session_id'], ['inspection_sessions.id'], name=op.f('fk_captures_session_id_inspection_sessions'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['station_id'], ['stations.id'], name=op.f('fk_captures_station_id_stations'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_captures'))
    )
    op.create_index(op.f('ix_captures_captured_at'), 'captures', ['captured_at'], unique=False)
    op.create_index(op.f('ix_captures_depth_digest'), 'captures', ['depth_digest'], unique=False)
    op.create_index(op.f('ix_captures_part_id'), 'captures', ['part_id'], unique=False)
    op.create_index(op.f('ix_captures_rgb_digest'), 'captures', ['rgb_digest'], unique=False)
    op.create_index(op.f('ix_captures_session_id'), 'captures', ['session_id'], unique=False)
    op.create_index(op.f('ix_captures_station_id'), 'captures', ['station_id'], unique=False)

    op.create_table('plans',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('capture_id', sa.String(length=32), nullable=False),
    sa.Column('session_id', sa.String(length=32), nullable=True),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('job_id', sa.String(length=32), nullable=True),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('plan_digest', sa.String(length=64), nullable=False),
    sa.Column('n_waypoints', sa.Integer(), nullable=False),
    sa.Column('n_lines', sa.Integer(), nullable=True),
    sa.Column('path_length_m', sa.Float(), nullable=True),
    sa.Column('reachable_fraction', sa.Float(), nullable=True),
    sa.Column('estimated_duration_s', sa.Float(), nullable=True),
    sa.Column('summary', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['capture_id'], ['captures.id'], name=op.f('fk_plans_capture_id_captures'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_plans_job_id_jobs'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_plans_part_id_parts'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['plan_digest'], ['artifacts.digest'], name=op.f('fk_plans_plan_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['session_id'], ['inspection_sessions.id'], name=op.f('fk_plans_session_id_inspection_sessions'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_plans'))
    )
    op.create_index(op.f('ix_plans_capture_id'), 'plans', ['capture_id'], unique=False)
    op.create_index(op.f('ix_plans_created_at'), 'plans', ['created_at'], unique=False)
    op.create_index(op.f('ix_plans_job_id'), 'plans', ['job_id'], unique=False)
    op.create_index(op.f('ix_plans_part_id'), 'plans', ['part_id'], unique=False)
    op.create_index(op.f('ix_plans_plan_digest'), 'plans', ['plan_digest'], unique=False)
    op.create_index(op.f('ix_plans_session_id'), 'plans', ['session_id'], unique=False)

    op.create_table('scans',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('plan_id', sa.String(length=32), nullable=True),
    sa.Column('station_id', sa.String(length=32), nullable=True),
    sa.Column('session_id', sa.String(length=32), nullable=True),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('job_id', sa.String(length=32), nullable=True),
    sa.Column('state', sa.Enum('pending', 'running', 'completed', 'aborted', 'failed', name='scan_state', native_enum=False, length=16), nullable=False),
    sa.Column('telemetry_digest', sa.String(length=64), nullable=True),
    sa.Column('summary_digest', sa.String(length=64), nullable=True),
    sa.Column('summary', sa.JSON(), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_scans_job_id_jobs'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_scans_part_id_parts'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['plan_id'], ['plans.id'], name=op.f('fk_scans_plan_id_plans'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['session_id'], ['inspection_sessions.id'], name=op.f('fk_scans_session_id_inspection_sessions'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['station_id'], ['stations.id'], name=op.f('fk_scans_station_id_stations'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['summary_digest'], ['artifacts.digest'], name=op.f('fk_scans_summary_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['telemetry_digest'], ['artifacts.digest'], name=op.f('fk_scans_telemetry_digest_artifacts'), ondelete='RESTRICT'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_scans'))
    )
    op.create_index(op.f('ix_scans_created_at'), 'scans', ['created_at'], unique=False)
    op.create_index(op.f('ix_scans_job_id'), 'scans', ['job_id'], unique=False)
    op.create_index(op.f('ix_scans_part_id'), 'scans', ['part_id'], unique=False)
    op.create_index(op.f('ix_scans_plan_id'), 'scans', ['plan_id'], unique=False)
    op.create_index(op.f('ix_scans_session_id'), 'scans', ['session_id'], unique=False)
    op.create_index(op.f('ix_scans_state'), 'scans', ['state'], unique=False)
    op.create_index(op.f('ix_scans_station_id'), 'scans', ['station_id'], unique=False)
    op.create_index(op.f('ix_scans_summary_digest'), 'scans', ['summary_digest'], unique=False)
    op.create_index(op.f('ix_scans_telemetry_digest'), 'scans', ['telemetry_digest'], unique=False)

    op.create_table('cscans',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('scan_id', sa.String(length=32), nullable=False),
    sa.Column('session_id', sa.String(length=32), nullable=True),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('kind', sa.Enum('amplitude', 'tof', 'thickness', 'friction', 'tap_energy', 'tap_modal', 'contact_time', name='cscan_kind', native_enum=False, length=16), nullable=False),
    sa.Column('image_digest', sa.String(length=64), nullable=True),
    sa.Column('grid_digest', sa.String(length=64), nullable=True),
    sa.Column('meta', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['grid_digest'], ['artifacts.digest'], name=op.f('fk_cscans_grid_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['image_digest'], ['artifacts.digest'], name=op.f('fk_cscans_image_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_cscans_part_id_parts'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['scan_id'], ['scans.id'], name=op.f('fk_cscans_scan_id_scans'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['session_id'], ['inspection_sessions.id'], name=op.f('fk_cscans_session_id_inspection_sessions'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_cscans'))
    )
    op.create_index(op.f('ix_cscans_created_at'), 'cscans', ['created_at'], unique=False)
    op.create_index(op.f('ix_cscans_grid_digest'), 'cscans', ['grid_digest'], unique=False)
    op.create_index(op.f('ix_cscans_image_digest'), 'cscans', ['image_digest'], unique=False)
    op.create_index(op.f('ix_cscans_kind'), 'cscans', ['kind'], unique=False)
    op.create_index(op.f('ix_cscans_part_id'), 'cscans', ['part_id'], unique=False)
    op.create_index(op.f('ix_cscans_scan_id'), 'cscans', ['scan_id'], unique=False)
    op.create_index(op.f('ix_cscans_session_id'), 'cscans', ['session_id'], unique=False)

    op.create_table('twins',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('scan_id', sa.String(length=32), nullable=True),
    sa.Column('session_id', sa.String(length=32), nullable=True),
    sa.Column('part_id', sa.String(length=32), nullable=True),
    sa.Column('job_id', sa.String(length=32), nullable=True),
    sa.Column('ply_digest', sa.String(length=64), nullable=True),
    sa.Column('glb_digest', sa.String(length=64), nullable=True),
    sa.Column('metrics', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint('scan_id IS NOT NULL OR session_id IS NOT NULL', name=op.f('ck_twins_scan_or_session')),
    sa.ForeignKeyConstraint(['glb_digest'], ['artifacts.digest'], name=op.f('fk_twins_glb_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_twins_job_id_jobs'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['part_id'], ['parts.id'], name=op.f('fk_twins_part_id_parts'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['ply_digest'], ['artifacts.digest'], name=op.f('fk_twins_ply_digest_artifacts'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['scan_id'], ['scans.id'], name=op.f('fk_twins_scan_id_scans'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['session_id'], ['inspection_sessions.id'], name=op.f('fk_twins_session_id_inspection_sessions'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_twins'))
    )
    op.create_index(op.f('ix_twins_created_at'), 'twins', ['created_at'], unique=False)
    op.create_index(op.f('ix_twins_glb_digest'), 'twins', ['glb_digest'], unique=False)
    op.create_index(op.f('ix_twins_job_id'), 'twins', ['job_id'], unique=False)
    op.create_index(op.f('ix_twins_part_id'), 'twins', ['part_id'], unique=False)
    op.create_index(op.f('ix_twins_ply_digest'), 'twins', ['ply_digest'], unique=False)
    op.create_index(op.f('ix_twins_scan_id'), 'twins', ['scan_id'], unique=False)
    op.create_index(op.f('ix_twins_session_id'), 'twins', ['session_id'], unique=False)


def downgrade() -> None:
    # Dropping a table drops its indexes; children go before the tables they reference.
    op.drop_table('twins')
    op.drop_table('cscans')
    op.drop_table('scans')
    op.drop_table('plans')
    op.drop_table('captures')
    op.drop_table('stitch_results')
    op.drop_table('stations')
    op.drop_table('qr_markers')
    op.drop_table('jobs')
    op.drop_table('inspection_sessions')
    op.drop_table('parts')
    op.drop_table('artifacts')
