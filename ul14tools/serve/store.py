"""The store: teams, phases, submissions and results in the database, submission files
content-addressed under ``SITE/files``. What the web server and ``ul14 submit`` will call:

- :meth:`Store.add_team` -> (team id, token shown once); :meth:`Store.team_for_token`;
- :meth:`Store.submit` -> :class:`Submitted` (an id, or the one-line problems of an invalid file),
  or :class:`Refused` (quota, phase closed, too large) before anything is counted;
- :meth:`Store.submissions_of` (a team's submissions), :meth:`Store.board` (rows per phase),
  :meth:`Store.visible_result` (what a team may see of its result), :meth:`Store.quota_left`;
- :meth:`Store.reveal`: the private part of a phase is shown from then on.

Before a phase is revealed nothing this API hands the web server holds a figure of the private
part or of the whole split (the whole less the public part would give the private part away):
the views and the board carry the public part's figures only.

Quotas are checked and the submission inserted in one transaction holding the team's row lock
(PostgreSQL ``FOR UPDATE``; SQLite ``BEGIN IMMEDIATE``), so parallel submits at the quota's edge
accept exactly the quota."""
from __future__ import annotations

import hashlib
import os
import re
import secrets
import time
import unicodedata
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import sessionmaker

from . import tokens
from .models import Job, Phase, Result, Setting, Submission, Team
from .partition import DEFAULT_PUBLIC_FRACTION, digest, partition

DAY_S = 86400
#: Settings every site has, with their defaults (stored as text in ``site_setting``).
DEFAULT_SETTINGS = {
    "name": "",
    "invalid_counts_against_quota": "false",  # an invalid file does not use up a submission
    "lease_seconds": "60",
    "max_attempts": "3",  # claims of one job before it is failed (a file that kills workers)
    "max_upload_bytes": str(256 << 20),
    # invalid files a team may send a UTC day on a phase, when they do not use up a submission:
    # each is stored and checked, so without a bound a token would be a way to fill the disk
    "max_invalid_per_day": "20",
}
MAX_NAME = 128
MAX_METHOD = 200
MAX_NOTES = 2000
#: which submission of a team counts on a phase's board (Phase.final_rule)
FINAL_RULES = ("best-public", "chosen")
PHASE_NAME = re.compile(r"[a-z0-9][a-z0-9_-]{0,63}")


class Refused(ValueError):
    """A submission or request refused before anything was stored or counted; one line.
    ``kind`` says why, for the web server's status code: ``quota``, ``closed``, ``size``,
    ``phase`` (no such phase), ``text`` (a bad name, method or notes) or ``refused``."""

    def __init__(self, message: str, kind: str = "refused"):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Submitted:
    id: int
    status: str  # "queued", or "invalid" when validated at once
    problems: tuple[str, ...] = ()


@dataclass(frozen=True)
class SubmissionView:
    id: int
    phase: str
    status: str
    filename: str
    method: str | None
    notes: str | None
    problems: tuple[str, ...]
    counts_against_quota: bool
    created_at: float
    #: once scored: the overall RDS fraction of ``part``, what the team may see: "public" before
    #: the phase is revealed, "whole" (the whole split) after
    rds: float | None
    part: str
    public_rds: float | None
    private_rds: float | None  # None until the phase is revealed
    chosen: bool = False  # the team chose it as its final submission (phases of rule "chosen")


@dataclass(frozen=True)
class BoardRow:
    team: str
    submission_id: int
    method: str | None
    rds: float  # of ``part``
    created_at: float
    part: str  # what ranks: "public" before the phase is revealed, "private" after
    chosen: bool = False  # counted because the team chose it (rule "chosen"), not as its best


def clean_text(value: str | None, what: str, limit: int, required: bool = False) -> str | None:
    """User text as the site keeps it, by the static board's rule (leaderboard/text.py): names
    that look the same are the same (invisible characters such as a bidi override or a zero
    width space dropped, white space collapsed, NFC), so two teams or methods cannot pass for
    one another. Control characters are refused (notes keep their newlines and tabs)."""
    from ..leaderboard.text import invisible

    multiline = what == "notes"
    if value is not None and any(unicodedata.category(c) == "Cc" and not (multiline and c in "\n\t")
                                 for c in value):
        raise Refused(f"{what} {value[:40]!r} holds control characters; give plain text", "text")
    if value is not None:
        value = "".join(c for c in value if not invisible(c) or (multiline and c in "\n\t"))
        value = value.strip() if multiline else " ".join(value.split())
        value = unicodedata.normalize("NFC", value)
    if not value:
        if required:
            raise Refused(f"{what} is empty or invisible; give a non-empty {what}", "text")
        return None
    if len(value) > limit:
        raise Refused(f"{what} is {len(value)} characters long; give at most {limit}", "text")
    return value


def file_suffix(filename: str) -> str:
    """The format the file is read as, from its name, as ``ul14 score`` chooses it."""
    suffix = Path(filename).suffix.lower()
    return {".jsonl": ".jsonl", ".ndjson": ".jsonl", ".json": ".json"}.get(suffix, ".csv")


def display_name(filename: str) -> str:
    """The uploaded file's base name for messages: never used as a path."""
    name = re.split(r"[\\/]", filename or "")[-1]
    name = "".join(c for c in name if unicodedata.category(c)[0] != "C").strip()
    return (name or "submission")[:MAX_NAME]


class Store:
    def __init__(self, engine, files_dir: str | Path, clock=time.time):
        self.engine = engine
        self.files_dir = Path(files_dir)
        self.clock = clock
        self.Session = sessionmaker(engine, expire_on_commit=False)
        self.postgres = engine.dialect.name == "postgresql"

    # --- settings ---------------------------------------------------------------------------
    def settings(self) -> dict[str, str]:
        with self.Session() as s:
            stored = {r.key: r.value for r in s.scalars(select(Setting))}
        return {**DEFAULT_SETTINGS, **stored}

    def setting_bool(self, key: str) -> bool:
        return self.settings()[key] == "true"

    def setting_int(self, key: str) -> int:
        return int(self.settings()[key])

    def set_settings(self, values: dict[str, str]) -> None:
        unknown = sorted(set(values) - set(DEFAULT_SETTINGS))
        if unknown:
            raise ValueError(f"unknown site setting(s): {', '.join(unknown)}; known: "
                             f"{', '.join(DEFAULT_SETTINGS)}")
        with self.Session.begin() as s:
            for key, value in values.items():
                s.merge(Setting(key=key, value=str(value)))

    # --- phases -----------------------------------------------------------------------------
    def add_phase(self, name: str, split_path: str, fingerprint: str, quota_per_day: int,
                  quota_total: int, starts_at=None, ends_at=None, labels_hidden=True,
                  partition_seed: int | None = None, query_names=None,
                  public_fraction: float = DEFAULT_PUBLIC_FRACTION, final_rule: str = "best-public") -> int:
        """``query_names`` (the split's): the partition is drawn now and its digest recorded, so
        that a bad fraction or a split too small is refused here, not by every worker. Refused
        (one line) for a bad name, a phase of that name, bad quotas or window, an unknown rule."""
        if not PHASE_NAME.fullmatch(name or ""):
            raise Refused(f"phase name {name!r}: give 1-64 lower-case letters, digits, '-' or '_', "
                          "starting with a letter or digit (dev, test, final-2027)", "text")
        _check_phase_values(name, quota_per_day, quota_total, starts_at, ends_at, final_rule)
        seed = secrets.randbelow(2 ** 31) if partition_seed is None else partition_seed
        drawn = None if query_names is None else digest(partition(query_names, seed, public_fraction))
        try:
            with self.Session.begin() as s:
                phase = Phase(name=name, split_path=str(split_path), fingerprint=fingerprint,
                              quota_per_day=quota_per_day, quota_total=quota_total, starts_at=starts_at,
                              ends_at=ends_at, labels_hidden=labels_hidden, partition_seed=seed,
                              public_fraction=public_fraction, partition_digest=drawn, final_rule=final_rule)
                s.add(phase)
                s.flush()
                return phase.id
        except IntegrityError:
            raise Refused(f"a phase named {name!r} exists already; change it with 'ul14 serve phase set' "
                          "or give another name", "refused") from None

    def phases(self) -> list[Phase]:
        with self.Session() as s:
            return list(s.scalars(select(Phase).order_by(Phase.id)))

    def set_phase(self, name: str, split=None, **changes) -> Phase:
        """Change a phase's ``starts_at``, ``ends_at`` (None: none), ``quota_per_day``,
        ``quota_total``, ``final_rule``, ``labels_hidden`` or ``public_fraction``; ``split``:
        (path, fingerprint, query names) of another split. Returns the phase as changed. In one
        transaction holding the phase's row lock; refused (one line, nothing changed) when:

        - the split, the public fraction or the labels change on a phase that has submissions
          (their results were scored on the old split and parts);
        - the final rule changes after the phase ended (its end passed, or it was revealed):
          the teams chose under the rule they were shown;
        - a phase that was revealed would be opened again (its end moved or cleared);
        - the values are bad (quotas below 1, an end before the start, an unknown rule)."""
        known = {"starts_at", "ends_at", "quota_per_day", "quota_total", "final_rule", "labels_hidden",
                 "public_fraction"}
        if set(changes) - known:
            raise ValueError(f"unknown phase setting(s): {', '.join(sorted(set(changes) - known))}")
        phase = self.phase(name)
        with self.Session.begin() as s:
            locked = s.execute(select(Phase).where(Phase.id == phase.id).with_for_update()).scalar_one()
            now = self.clock()
            values = {k: getattr(locked, k) for k in known} | changes
            _check_phase_values(name, values["quota_per_day"], values["quota_total"], values["starts_at"],
                                values["ends_at"], values["final_rule"])
            repartition = split is not None or ("public_fraction" in changes
                                                and changes["public_fraction"] != locked.public_fraction)
            relabel = "labels_hidden" in changes and changes["labels_hidden"] != locked.labels_hidden
            if repartition or relabel:
                held = s.scalar(select(func.count()).select_from(Submission)
                                .where(Submission.phase_id == locked.id))
                if held:
                    what = " and ".join(w for w, changed in (
                        ("split", split is not None), ("public fraction", "public_fraction" in changes and
                                                       changes["public_fraction"] != locked.public_fraction),
                        ("labels", relabel)) if changed)
                    raise Refused(f"phase {name!r} has {held} submission{'s' if held != 1 else ''}: its {what} "
                                  "cannot change (they were scored on the old one); add a new phase "
                                  "('ul14 serve phase add')", "refused")
            if "final_rule" in changes and changes["final_rule"] != locked.final_rule and _ended(locked, now):
                raise Refused(f"phase {name!r} ended at {_utc(_end_of(locked))}: its final rule "
                              f"({locked.final_rule}) cannot change any more", "closed")
            if locked.revealed_at is not None and ("ends_at" in changes and changes["ends_at"] != locked.ends_at):
                raise Refused(f"phase {name!r} was revealed at {_utc(locked.revealed_at)}: its end cannot "
                              "change (a revealed phase takes no more submissions)", "closed")
            for key, value in changes.items():
                setattr(locked, key, value)
            if repartition:
                if split is None:
                    raise Refused(f"phase {name!r}: give --split with --public-fraction (the partition "
                                  "is drawn on the split's queries; the same split again is fine)", "text")
                path, fingerprint, names = split
                seed = secrets.randbelow(2 ** 31)
                locked.partition_digest = digest(partition(names, seed, values["public_fraction"]))
                locked.split_path, locked.fingerprint, locked.partition_seed = str(path), fingerprint, seed
            s.flush()
            return locked

    def phase(self, name: str) -> Phase:
        with self.Session() as s:
            phase = s.scalar(select(Phase).where(Phase.name == name))
            if phase is None:
                known = ", ".join(s.scalars(select(Phase.name).order_by(Phase.id))) or "none"
                raise Refused(f"no phase {name!r}; the site's phases: {known}", "phase")
            return phase

    def phase_by_id(self, phase_id: int) -> Phase:
        with self.Session() as s:
            return s.get(Phase, phase_id)

    # --- teams ------------------------------------------------------------------------------
    def add_team(self, name: str) -> tuple[int, str]:
        """(team id, token): the token is returned once and stored only hashed."""
        name = clean_text(name, "team name", MAX_NAME, required=True)
        token_id, token = tokens.new_token()
        try:
            with self.Session.begin() as s:
                team = Team(name=name, token_id=token_id, token_hash=tokens.hash_token(token),
                            created_at=self.clock())
                s.add(team)
                s.flush()
                return team.id, token
        except IntegrityError:
            raise Refused(f"a team named {name!r} exists already; give another name") from None

    def team_for_token(self, token: str) -> Team | None:
        """The team whose token this is, or None; the hash is compared in constant time and
        computed for an unknown token too."""
        token_id = tokens.token_id_of(token)
        team = None
        if token_id is not None:
            with self.Session() as s:
                team = s.scalar(select(Team).where(Team.token_id == token_id))
        return team if tokens.verify(token, team.token_hash if team else None) else None

    def teams(self) -> list[Team]:
        with self.Session() as s:
            return list(s.scalars(select(Team).order_by(Team.id)))

    # --- files ------------------------------------------------------------------------------
    def file_path(self, sha256: str, suffix: str) -> Path:
        assert re.fullmatch(r"[0-9a-f]{64}", sha256) and suffix in (".csv", ".jsonl", ".json")
        return self.files_dir / sha256[:2] / f"{sha256}{suffix}"

    def _incoming(self, data: bytes, suffix: str) -> Path:
        """The upload in files/ under a temporary name (checked there, kept only if accepted)."""
        self.files_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.files_dir / f".incoming-{secrets.token_hex(8)}{suffix}"
        tmp.write_bytes(data)
        return tmp

    def restore_file(self, data: bytes, sha: str, suffix: str) -> None:
        """A file of an export (its sha256 checked by the reader) back under its address."""
        self._keep(self._incoming(data, suffix), sha, suffix)

    def _keep(self, tmp: Path, sha: str, suffix: str) -> None:
        """The accepted upload under its content address (the same bytes are stored once)."""
        path = self.file_path(sha, suffix)
        path.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, path)

    # --- submissions ------------------------------------------------------------------------
    def quota_used(self, s, team_id: int, phase: Phase, now: float) -> tuple[int, int]:
        counted = select(func.count()).select_from(Submission).where(
            Submission.team_id == team_id, Submission.phase_id == phase.id,
            Submission.counts_against_quota.is_(True))
        today = s.scalar(counted.where(Submission.created_at >= now - now % DAY_S))
        return today, s.scalar(counted)

    def _refuse_over_quota(self, s, team_id: int, phase: Phase, now: float, counts: bool,
                           invalid_limit: int) -> None:
        """Refused (kind "quota") when the team may not submit now: its submissions used up, or
        (for a file that does not count) its ``invalid_limit`` invalid files of today. Reads in
        ``s`` only (inside the team's lock a second session would wait for the lock itself)."""
        if counts:
            today, total = self.quota_used(s, team_id, phase, now)
            if total >= phase.quota_total:
                raise Refused(f"the team has used all {phase.quota_total} submissions of phase "
                              f"{phase.name!r}", "quota")
            if today >= phase.quota_per_day:
                raise Refused(f"the team has used its {phase.quota_per_day} submissions of today "
                              f"on phase {phase.name!r}; more from {_utc(now - now % DAY_S + DAY_S)}", "quota")
        else:
            invalid = s.scalar(select(func.count()).select_from(Submission).where(
                Submission.team_id == team_id, Submission.phase_id == phase.id,
                Submission.status == "invalid", Submission.created_at >= now - now % DAY_S))
            if invalid >= invalid_limit:
                raise Refused(f"the team has sent {invalid} invalid files today on phase {phase.name!r}, "
                              f"the most this site takes; fix the file (ul14 validate) and send it from "
                              f"{_utc(now - now % DAY_S + DAY_S)}", "quota")

    @staticmethod
    def _refuse_closed(phase, now: float) -> None:
        """Refused (kind "closed") outside the phase's window, or once it is revealed."""
        if phase.starts_at is not None and now < phase.starts_at:
            raise Refused(f"phase {phase.name!r} opens at {_utc(phase.starts_at)}; submit then", "closed")
        if phase.ends_at is not None and now >= phase.ends_at:
            raise Refused(f"phase {phase.name!r} closed at {_utc(phase.ends_at)}; it takes no more submissions", "closed")
        if phase.revealed_at is not None:  # a reveal sets the end too; this for rows made otherwise
            raise Refused(f"phase {phase.name!r} was revealed at {_utc(phase.revealed_at)}; it takes no more "
                          "submissions", "closed")

    def quota_left(self, team_id: int, phase_name: str) -> tuple[int, int]:
        """(left today, left in all) for the team on the phase."""
        phase = self.phase(phase_name)
        with self.Session() as s:
            today, total = self.quota_used(s, team_id, phase, self.clock())
        return max(0, phase.quota_per_day - today), max(0, phase.quota_total - total)

    def submit(self, team_id: int, phase_name: str, data: bytes, filename: str,
               method: str | None = None, notes: str | None = None, scorer=None) -> Submitted:
        """Store a file for a team and queue it. With a ``scorer``
        (:class:`~ul14tools.serve.scorer.Scorer`) the file is validated at once: an invalid
        one is recorded as such with its problems and never queued. Raises :class:`Refused`
        (nothing stored in the database) when the phase is closed or the quota is used up."""
        now = self.clock()
        phase = self.phase(phase_name)
        self._refuse_closed(phase, now)
        cap = self.setting_int("max_upload_bytes")
        if len(data) > cap:
            raise Refused(f"the file is {len(data)} bytes; this site takes at most {cap}", "size")
        method = clean_text(method, "method", MAX_METHOD)
        notes = clean_text(notes, "notes", MAX_NOTES)
        name, suffix = display_name(filename), file_suffix(filename)
        invalid_limit = self.setting_int("max_invalid_per_day")
        with self.Session() as s:  # before anything is stored: a team at its quota costs no disk
            self._refuse_over_quota(s, team_id, phase, now, True, invalid_limit)
        sha = hashlib.sha256(data).hexdigest()
        tmp = self._incoming(data, suffix)
        try:
            return self._record(team_id, phase, now, tmp, sha, suffix, name, method, notes, scorer,
                                invalid_limit)
        finally:  # refused, or failed: the upload is not kept
            tmp.unlink(missing_ok=True)

    def _record(self, team_id, phase, now, tmp, sha, suffix, name, method, notes, scorer,
                invalid_limit) -> Submitted:
        problems = None
        if scorer is not None:
            from .scorer import PhaseUnavailable

            try:
                problems = scorer.problems(phase, tmp, name)
            except PhaseUnavailable:
                pass  # this machine lacks the split: a worker validates it instead
        counts = problems is None or self.setting_bool("invalid_counts_against_quota")
        with self.Session.begin() as s:
            # the team's row lock serialises this team's submits (SQLite: BEGIN IMMEDIATE does)
            s.execute(select(Team.id).where(Team.id == team_id).with_for_update())
            # the phase's state read again under a shared lock of its row, which a reveal's
            # FOR UPDATE waits for (and this waits for a reveal's): a submission is never taken
            # into a phase that a reveal closed meanwhile (the time read again too, once the lock
            # is held: a reveal that closed the phase after ``now`` was taken set its end later)
            self._refuse_closed(s.execute(select(Phase.name, Phase.starts_at, Phase.ends_at, Phase.revealed_at)
                                          .where(Phase.id == phase.id).with_for_update(read=True)).one(),
                                max(now, self.clock()))
            self._refuse_over_quota(s, team_id, phase, now, counts, invalid_limit)
            sub = Submission(team_id=team_id, phase_id=phase.id, sha256=sha, suffix=suffix,
                             filename=name, method=method, notes=notes,
                             status="queued" if problems is None else "invalid",
                             problems="\n".join(problems) if problems else None,
                             counts_against_quota=counts, created_at=now, updated_at=now)
            s.add(sub)
            s.flush()
            if problems is None:
                s.add(Job(submission_id=sub.id, done=False, attempts=0))
            # kept before the commit, so that a worker claiming the job finds the file; a commit
            # that then fails leaves it unreferenced, never a submission without its file
            self._keep(tmp, sha, suffix)
            return Submitted(sub.id, sub.status, tuple(problems or ()))

    def submission(self, submission_id: int) -> Submission | None:
        with self.Session() as s:
            return s.get(Submission, submission_id)

    def submissions_of(self, team_id: int, phase_name: str | None = None) -> list[SubmissionView]:
        with self.Session() as s:
            q = (select(Submission, Phase.name, Phase.revealed_at, Result.rds, Result.public_rds,
                        Result.private_rds).join(Phase, Phase.id == Submission.phase_id)
                 .outerjoin(Result, Result.submission_id == Submission.id)
                 .where(Submission.team_id == team_id).order_by(Submission.id))
            if phase_name is not None:
                q = q.where(Phase.name == phase_name)
            views = []
            for sub, phase, revealed_at, rds, public_rds, private_rds in s.execute(q):
                revealed = revealed_at is not None
                views.append(SubmissionView(
                    sub.id, phase, sub.status, sub.filename, sub.method, sub.notes,
                    tuple(sub.problems.split("\n")) if sub.problems else (), sub.counts_against_quota,
                    sub.created_at, rds if revealed else public_rds, "whole" if revealed else "public",
                    public_rds, private_rds if revealed else None, sub.chosen_at is not None))
            return views

    def result_json(self, submission_id: int) -> str | None:
        with self.Session() as s:
            return s.scalar(select(Result.result_json).where(Result.submission_id == submission_id))

    def visible_result(self, submission_id: int, part: str | None = None) -> tuple[str, str] | None:
        """(part, result JSON) of a scored submission as its team may see it: ``part`` None is
        the public part before the phase is revealed and the whole split after; "public",
        "private" or "whole" asks for one, and the last two are :class:`Refused` (kind
        ``hidden``) before the reveal. None when there is no such result."""
        if part not in (None, "public", "private", "whole"):
            raise Refused(f"part {part!r}: give public, private or whole", "text")
        with self.Session() as s:
            row = s.execute(select(Result, Phase.name, Phase.revealed_at)
                            .join(Submission, Submission.id == Result.submission_id)
                            .join(Phase, Phase.id == Submission.phase_id)
                            .where(Result.submission_id == submission_id)).first()
        if row is None:
            return None
        result, phase, revealed_at = row
        part = part or ("public" if revealed_at is None else "whole")
        if part != "public" and revealed_at is None:
            raise Refused(f"phase {phase!r} is not revealed: only the public part's result is shown", "hidden")
        text = {"public": result.public_json, "private": result.private_json, "whole": result.result_json}[part]
        return None if text is None else (part, text)

    def part_json(self, submission_id: int, part: str) -> str | None:
        """The stored result JSON of one part, for the board's rows (no check of the reveal)."""
        column = {"public": Result.public_json, "private": Result.private_json}[part]
        with self.Session() as s:
            return s.scalar(select(column).where(Result.submission_id == submission_id))

    def without_parts(self, phase_id: int) -> int:
        """Scored submissions of the phase whose result has no parts (stored before the partition
        existed, a site of schema 0001): not on the board until ``ul14 serve rescore``."""
        with self.Session() as s:
            return s.scalar(select(func.count()).select_from(Result)
                            .join(Submission, Submission.id == Result.submission_id)
                            .where(Submission.phase_id == phase_id, Result.public_rds.is_(None)))

    def board(self, phase_name: str) -> list[BoardRow]:
        """Each team's counted submission on the phase, best first. Which one counts is the
        phase's final rule: "best-public", the team's best on the public part (the highest
        public RDS, the earliest of equal ones), chosen without the private part, as a team
        could; "chosen", the one the team chose (:meth:`choose_final`), and its best on the
        public part while it has chosen none. Before the reveal it ranks by its public RDS;
        after, by its private RDS. Results without parts (stored before the partition existed)
        do not count."""
        phase = self.phase(phase_name)
        with self.Session() as s:
            rows = s.execute(select(Team.name, Submission.id, Submission.method, Result.public_rds,
                                    Submission.created_at, Result.private_rds, Submission.chosen_at)
                             .join(Submission, Submission.team_id == Team.id)
                             .join(Result, Result.submission_id == Submission.id)
                             .where(Submission.phase_id == phase.id, Result.public_rds.is_not(None))
                             .order_by(Result.public_rds.desc(), Submission.created_at, Submission.id)).all()
        chosen: dict[str, tuple] = {}
        for row in rows:
            chosen.setdefault(row[0], row)
        if phase.final_rule == "chosen":
            for row in rows:
                if row[6] is not None:
                    chosen[row[0]] = row
        picked = sorted(chosen.values(), key=lambda r: (-r[3], r[4], r[1]))
        if phase.revealed_at is None:
            return [BoardRow(t, sid, m, public, at, "public", c is not None and phase.final_rule == "chosen")
                    for t, sid, m, public, at, _, c in picked]
        ranked = sorted(picked, key=lambda r: (-r[5], r[4], r[1]))
        return [BoardRow(t, sid, m, private, at, "private", c is not None and phase.final_rule == "chosen")
                for t, sid, m, _, at, private, c in ranked]

    def choose_final(self, team_id: int, submission_id: int) -> float:
        """Mark the team's scored submission as its final one on its phase (rule "chosen"):
        the board counts it from now on, and any earlier choice of the team on the phase is
        undone. Returns the time recorded. Refused (one line, nothing changed): another team's
        or an unknown submission (kind ``missing``, as the one for an unknown id), a phase whose
        rule is not "chosen" or a submission not scored with its parts (``refused``), a phase
        that ended (``closed``: after the end a choice no longer changes). In one transaction
        holding the team's row lock, then the phase's (shared, as a submit's)."""
        with self.Session.begin() as s:
            s.execute(select(Team.id).where(Team.id == team_id).with_for_update())
            sub = s.scalar(select(Submission).where(Submission.id == submission_id,
                                                    Submission.team_id == team_id))
            if sub is None:
                raise Refused(f"no submission {submission_id} of this team", "missing")
            phase = s.execute(select(Phase).where(Phase.id == sub.phase_id).with_for_update(read=True)).scalar_one()
            now = self.clock()
            if phase.final_rule != "chosen":
                raise Refused(f"phase {phase.name!r} counts each team's best on the public part: there is no "
                              "final submission to choose", "refused")
            if _ended(phase, now):
                raise Refused(f"phase {phase.name!r} ended at {_utc(_end_of(phase))}: the final choice cannot "
                              "change any more", "closed")
            scored = s.scalar(select(Result.public_rds).where(Result.submission_id == sub.id))
            if sub.status != "scored" or scored is None:
                raise Refused(f"submission {sub.id} is {sub.status}"
                              f"{' without parts' if sub.status == 'scored' else ''}: only a scored "
                              "submission can be the final one", "refused")
            for other in s.scalars(select(Submission).where(Submission.team_id == team_id,
                                                            Submission.phase_id == phase.id,
                                                            Submission.chosen_at.is_not(None))):
                other.chosen_at = None
            s.flush()
            sub.chosen_at = now
            return now

    def open_jobs(self, phase_id: int, s=None) -> int:
        """The phase's submissions still queued or being scored (their jobs not done)."""
        q = (select(func.count()).select_from(Job).join(Submission, Submission.id == Job.submission_id)
             .where(Submission.phase_id == phase_id, Job.done.is_(False)))
        if s is not None:
            return s.scalar(q)
        with self.Session() as s:
            return s.scalar(q)

    def reveal(self, phase_name: str) -> float:
        """Show the phase's private part from now on, and close it to submissions (a team must
        not tune on the private figures); returns the time recorded. Refused (one line) for an
        unknown phase and for one revealed already: a reveal happens once.

        The phase's row is locked (``FOR UPDATE``; a submit reads it under a shared lock in the
        transaction that inserts the submission), so that no submission enters the phase once
        this closed it. While submissions of the phase are still queued or being scored it is
        :class:`Refused` (kind ``open``, naming how many) after closing the phase to submissions
        (its end set to now, committed): the board must not rank before they are scored; reveal
        again once the workers have scored them."""
        phase = self.phase(phase_name)
        from . import jobs

        jobs.requeue_expired(self)  # jobs past their last attempt are failed, not open
        with self.Session.begin() as s:
            locked = s.execute(select(Phase).where(Phase.id == phase.id).with_for_update()).scalar_one()
            if locked.revealed_at is not None:
                raise Refused(f"phase {phase.name!r} was revealed already, at {_utc(locked.revealed_at)}; a reveal "
                              "happens once", "refused")
            now = self.clock()
            if locked.ends_at is None or locked.ends_at > now:
                locked.ends_at = now  # closed from now on, whether the reveal is done below or not
            waiting = self.open_jobs(phase.id, s)
            if not waiting:
                locked.revealed_at = now
        if waiting:  # the closing is committed; the reveal is not done
            raise Refused(f"phase {phase.name!r} has {waiting} submission{'s' if waiting != 1 else ''} still "
                          f"queued or being scored; it is closed to submissions since {_utc(locked.ends_at)}; "
                          "reveal it once the workers have scored them (or give --wait SECONDS)", "open")
        return now


def _utc(t: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(t))


def _end_of(phase) -> float | None:
    """When the phase ended or ends: its end, or its reveal when that came first."""
    ends = [t for t in (phase.ends_at, phase.revealed_at) if t is not None]
    return min(ends) if ends else None


def _ended(phase, now: float) -> bool:
    end = _end_of(phase)
    return end is not None and now >= end


def _check_phase_values(name, quota_per_day, quota_total, starts_at, ends_at, final_rule) -> None:
    if quota_per_day < 1 or quota_total < 1:
        raise Refused(f"phase {name!r}: the quotas must be at least 1 (got {quota_per_day} a day, "
                      f"{quota_total} in all)", "text")
    if starts_at is not None and ends_at is not None and ends_at <= starts_at:
        raise Refused(f"phase {name!r}: its end {_utc(ends_at)} is not after its start {_utc(starts_at)}; "
                      "give an end after the start", "text")
    if final_rule not in FINAL_RULES:
        raise Refused(f"phase {name!r}: final rule {final_rule!r}: give {' or '.join(FINAL_RULES)}", "text")
