"""The tables. Times are UTC epoch seconds (floats): the same type and comparison on SQLite and
PostgreSQL, and no time-zone conversion between machines."""
from __future__ import annotations

from sqlalchemy import (Boolean, Float, ForeignKey, Index, Integer, String, Text, UniqueConstraint)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

#: Submission states. queued -> scoring -> scored | invalid | failed; a lost lease goes back to queued.
STATUSES = ("queued", "scoring", "scored", "invalid", "failed")


class Base(DeclarativeBase):
    pass


class Setting(Base):
    """Site-wide settings, one row per key (name, count_invalid, lease_seconds, ...)."""

    __tablename__ = "site_setting"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


class Team(Base):
    __tablename__ = "team"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)
    # the token's public part finds the row; only a salted scrypt hash of the whole token is kept
    token_id: Mapped[str] = mapped_column(String(32), unique=True)
    token_hash: Mapped[str] = mapped_column(String(256))
    created_at: Mapped[float] = mapped_column(Float)


class Phase(Base):
    __tablename__ = "phase"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    split_path: Mapped[str] = mapped_column(Text)
    fingerprint: Mapped[str] = mapped_column(String(128))
    starts_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    ends_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    quota_per_day: Mapped[int] = mapped_column(Integer)
    quota_total: Mapped[int] = mapped_column(Integer)
    partition_seed: Mapped[int] = mapped_column(Integer)
    labels_hidden: Mapped[bool] = mapped_column(Boolean)
    #: the share of the queries in the public part (partition.py has the rule)
    public_fraction: Mapped[float] = mapped_column(Float, server_default="0.5")
    #: partition.digest of the partition drawn at init; a worker drawing another one refuses
    partition_digest: Mapped[str | None] = mapped_column(String(64), nullable=True)
    #: when ``ul14 serve reveal`` showed the private part; None: not revealed
    revealed_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: which submission of a team counts: "best-public" (its best on the public part) or "chosen"
    #: (the one the team marked final; its best on the public part until it chooses)
    final_rule: Mapped[str] = mapped_column(String(16), server_default="best-public")


class Submission(Base):
    __tablename__ = "submission"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    team_id: Mapped[int] = mapped_column(ForeignKey("team.id"))
    phase_id: Mapped[int] = mapped_column(ForeignKey("phase.id"))
    sha256: Mapped[str] = mapped_column(String(64))
    #: what the file is read as: .csv, .jsonl or .json (chosen from the uploaded name)
    suffix: Mapped[str] = mapped_column(String(8))
    #: the uploaded file's base name, for messages and the result's "submission" only
    filename: Mapped[str] = mapped_column(String(128))
    method: Mapped[str | None] = mapped_column(String(200), nullable=True)
    notes: Mapped[str | None] = mapped_column(Text, nullable=True)
    status: Mapped[str] = mapped_column(String(16))
    #: invalid: the one-line problems, newline-separated; failed: why (not the file's fault)
    problems: Mapped[str | None] = mapped_column(Text, nullable=True)
    counts_against_quota: Mapped[bool] = mapped_column(Boolean)
    created_at: Mapped[float] = mapped_column(Float)
    updated_at: Mapped[float] = mapped_column(Float)
    #: when the team chose this submission as its final one (phases of final_rule "chosen");
    #: None: not chosen. At most one per team and phase (Store.choose_final keeps it so)
    chosen_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    __table_args__ = (Index("ix_submission_team_phase", "team_id", "phase_id", "created_at"),
                      Index("ix_submission_status", "status"))


class Job(Base):
    """The lease of a submission being scored. lease_id changes on every claim, so a worker whose
    lease was taken over can neither heartbeat nor commit."""

    __tablename__ = "job"
    submission_id: Mapped[int] = mapped_column(ForeignKey("submission.id"), primary_key=True)
    done: Mapped[bool] = mapped_column(Boolean)
    worker_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    lease_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_expires_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    attempts: Mapped[int] = mapped_column(Integer)
    __table_args__ = (Index("ix_job_open", "done", "lease_expires_at"),)


class Result(Base):
    """The result JSON, exactly as ``ul14 score --json`` writes it, on the whole split and on
    each part of the partition (as it writes it for a split of only that part's queries); one
    per submission. The parts are None only for results stored before they existed."""

    __tablename__ = "result"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    submission_id: Mapped[int] = mapped_column(ForeignKey("submission.id"))
    result_json: Mapped[str] = mapped_column(Text)
    rds: Mapped[float] = mapped_column(Float)  # overall RDS fraction, for ordering boards in SQL
    public_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    public_rds: Mapped[float | None] = mapped_column(Float, nullable=True)
    private_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    private_rds: Mapped[float | None] = mapped_column(Float, nullable=True)
    worker_id: Mapped[str] = mapped_column(String(128))
    scored_at: Mapped[float] = mapped_column(Float)
    __table_args__ = (UniqueConstraint("submission_id", name="uq_result_submission"),)
