"""The job queue: a submission is a job that one worker at a time holds with a lease.

- :func:`claim`: PostgreSQL ``SELECT ... FOR UPDATE SKIP LOCKED`` (concurrent workers skip each
  other's rows instead of waiting); SQLite one conditional ``UPDATE ... RETURNING`` inside
  ``BEGIN IMMEDIATE`` (one writer at a time). Either way a job is handed to one worker, and every
  claim draws a new ``lease_id``.
- :func:`heartbeat` extends the lease while the holder still has it.
- :func:`finish`: marks the job done only ``WHERE lease_id = <the holder's>``, in the same
  transaction that inserts the result (unique per submission) and sets the status, so a worker
  whose lease was taken over commits nothing (:class:`LeaseLost`).
- :func:`requeue_expired`: a dead worker's job goes back to ``queued`` when its lease expires;
  after ``max_attempts`` claims it is failed, and a failed job gives the quota back.
"""
from __future__ import annotations

import secrets
from dataclasses import dataclass

from sqlalchemy import text

from .models import Result


class LeaseLost(RuntimeError):
    """The lease expired and was taken over (or the job is done): nothing was committed."""


@dataclass(frozen=True)
class Lease:
    submission_id: int
    lease_id: str
    worker_id: str
    attempt: int


_OPEN = "done = :no AND attempts < :max AND (lease_expires_at IS NULL OR lease_expires_at < :now)"


def claim(store, worker_id: str, lease_s: float | None = None) -> Lease | None:
    """The oldest open job for this worker, or None when there is none."""
    lease_s = store.setting_int("lease_seconds") if lease_s is None else lease_s
    max_attempts = store.setting_int("max_attempts")
    now = store.clock()
    lease_id = secrets.token_hex(16)
    args = {"no": False, "max": max_attempts, "now": now, "w": worker_id, "l": lease_id,
            "exp": now + lease_s}
    with store.engine.begin() as conn:
        if store.postgres:
            row = conn.execute(text(f"SELECT submission_id FROM job WHERE {_OPEN} "
                                    "ORDER BY submission_id LIMIT 1 FOR UPDATE SKIP LOCKED"), args).first()
            if row is None:
                return None
            row = conn.execute(text("UPDATE job SET worker_id = :w, lease_id = :l, lease_expires_at = :exp, "
                                    "attempts = attempts + 1 WHERE submission_id = :s "
                                    "RETURNING submission_id, attempts"), {**args, "s": row[0]}).first()
        else:
            # the WHERE is repeated outside the subquery: the row is taken only if still open
            row = conn.execute(text("UPDATE job SET worker_id = :w, lease_id = :l, lease_expires_at = :exp, "
                                    "attempts = attempts + 1 WHERE submission_id = (SELECT submission_id "
                                    f"FROM job WHERE {_OPEN} ORDER BY submission_id LIMIT 1) AND {_OPEN} "
                                    "RETURNING submission_id, attempts"), args).first()
            if row is None:
                return None
        conn.execute(text("UPDATE submission SET status = 'scoring', updated_at = :now WHERE id = :s"),
                     {"now": now, "s": row[0]})
    return Lease(row[0], lease_id, worker_id, row[1])


def heartbeat(store, lease: Lease, lease_s: float | None = None) -> None:
    """Extend the lease by ``lease_s`` from now; :class:`LeaseLost` if it is no longer held."""
    lease_s = store.setting_int("lease_seconds") if lease_s is None else lease_s
    with store.engine.begin() as conn:
        done = conn.execute(text("UPDATE job SET lease_expires_at = :exp WHERE submission_id = :s "
                                 "AND lease_id = :l AND done = :no"),
                            {"exp": store.clock() + lease_s, "s": lease.submission_id,
                             "l": lease.lease_id, "no": False})
        if done.rowcount != 1:
            raise LeaseLost(f"submission {lease.submission_id}: the lease of {lease.worker_id} was lost")


def finish(store, lease: Lease, status: str, result_json: str | None = None, rds: float | None = None,
           problems: str | None = None, parts: dict | None = None) -> None:
    """Record the outcome of a held job, atomically with ending the lease.

    ``scored``: the result row (``parts``: part name -> (result JSON, RDS), stored beside the
    whole split's); ``invalid``: the file's problems (counted against the quota as the site
    says); ``failed``: not the file's fault, the quota is given back; ``retry``: a
    failure worth another try (the job is queued again, the attempt is kept); ``release``: the
    worker stops (Ctrl-C) and hands the job back at once, the attempt not counted."""
    assert status in ("scored", "invalid", "failed", "retry", "release")
    now = store.clock()
    counts_invalid = store.setting_bool("invalid_counts_against_quota")
    with store.Session.begin() as s:
        args = {"s": lease.submission_id, "l": lease.lease_id, "no": False, "yes": True, "now": now}
        if status in ("retry", "release"):
            ended = s.execute(text("UPDATE job SET worker_id = NULL, lease_id = NULL, lease_expires_at = NULL"
                                   + (", attempts = attempts - 1" if status == "release" else "")
                                   + " WHERE submission_id = :s AND lease_id = :l AND done = :no"), args)
        else:
            ended = s.execute(text("UPDATE job SET done = :yes, lease_expires_at = NULL "
                                   "WHERE submission_id = :s AND lease_id = :l AND done = :no"), args)
        if ended.rowcount != 1:
            raise LeaseLost(f"submission {lease.submission_id}: the lease of {lease.worker_id} was "
                            "lost; its outcome was not recorded")
        if status == "scored":
            part = {f"{name}_{k}": v for name, (j, r) in (parts or {}).items()
                    for k, v in (("json", j), ("rds", r))}
            s.add(Result(submission_id=lease.submission_id, result_json=result_json, rds=rds,
                         worker_id=lease.worker_id, scored_at=now, **part))
        counts = {"scored": None, "retry": None, "release": None, "failed": False,
                  "invalid": counts_invalid}[status]
        if status == "release":
            status, problems = "retry", None
        s.execute(text("UPDATE submission SET status = :st, problems = :p, updated_at = :now"
                       + (", counts_against_quota = :c" if counts is not None else "") + " WHERE id = :s"),
                  {**args, "st": "queued" if status == "retry" else status, "p": problems, "c": counts})


def requeue_expired(store) -> int:
    """Put jobs whose lease expired back in the queue (status ``queued``), and fail those claimed
    ``max_attempts`` times (their quota given back). Returns how many were re-queued."""
    now = store.clock()
    args = {"no": False, "yes": True, "now": now, "max": store.setting_int("max_attempts")}
    expired = "done = :no AND lease_expires_at IS NOT NULL AND lease_expires_at < :now"
    with store.engine.begin() as conn:
        gone = [r[0] for r in conn.execute(text(f"UPDATE job SET done = :yes, lease_expires_at = NULL "
                                                f"WHERE {expired} AND attempts >= :max RETURNING submission_id"),
                                           args)]
        for sid in gone:
            conn.execute(text("UPDATE submission SET status = 'failed', counts_against_quota = :no, "
                              "problems = :p, updated_at = :now WHERE id = :s"),
                         {**args, "s": sid, "p": f"scoring stopped {args['max']} times without an "
                                                 "outcome (worker killed or stuck); not counted"})
        back = [r[0] for r in conn.execute(text(f"UPDATE job SET worker_id = NULL, lease_id = NULL, "
                                                f"lease_expires_at = NULL WHERE {expired} "
                                                "RETURNING submission_id"), args)]
        for sid in back:
            conn.execute(text("UPDATE submission SET status = 'queued', updated_at = :now WHERE id = :s"),
                         {**args, "s": sid})
    return len(back)


def open_jobs(store) -> int:
    with store.engine.connect() as conn:
        return conn.execute(text("SELECT count(*) FROM job WHERE done = :no"), {"no": False}).scalar()
