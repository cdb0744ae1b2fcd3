"""The web server of ``ul14 serve run`` (Starlette under uvicorn): the JSON API that ``ul14
submit`` uses and the pages (board, team page, submit form, rules), on the :class:`Store`.

What it guards, and how (docs/serve.md says it plainly):

- a team is its token (``Authorization: Bearer``) or a server-side session made from it (cookie
  HttpOnly, SameSite=Strict); a wrong token is 401, never saying whether the team exists, and
  after ``Throttle.limit`` wrong tokens from one address within a window every attempt from it
  is 429 until the window has passed;
- a team sees only its own submissions (another team's id is 404, as an unknown one);
- an upload is read in chunks and dropped at the site's cap (413, nothing stored);
- the pages' forms carry a session-bound CSRF token; every value in a page is escaped;
- no request names a file: files are stored and found by their sha256 only."""
from __future__ import annotations

import hmac
import json
import secrets
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, RedirectResponse, Response
from starlette.routing import Route

from . import scorer as scoring
from .store import Refused


def rule_text(phase) -> str:
    """What decides a phase's ranking, printed on its board and rules page (Store.board's rule)."""
    pct = f"{100 * phase.public_fraction:g} %"
    best = (f"best scored submission on the public part of the test queries ({pct} of them, drawn by "
            "a seeded rule), the highest public-part RDS (the earliest of equal ones)")
    if phase.final_rule == "chosen":
        counts = ("the submission each team chose as its final one (the 'count this one' button of the team "
                  "page, or POST /api/submissions/ID/final), which it may change until the phase ends"
                  f"{' at ' + _utc(phase.ends_at) if phase.ends_at is not None else ''} and not after; "
                  f"while a team has chosen none, its {best}")
    else:
        counts = f"each team's {best}"
    if phase.revealed_at is None:
        ranks = ("Until the phase is revealed the board ranks it by its public part and shows only "
                 "the public part's figures; at the reveal it is ranked by the private part (the other queries).")
    else:
        ranks = (f"The phase was revealed at {_utc(phase.revealed_at)}: the board ranks that submission "
                 "by its private part (the other queries) and shows the private part's figures.")
    text = f"{counts}. {ranks} Invalid and failed submissions never count."
    if phase.partition_digest is None:
        text += (f" {NO_PARTITION} The results scored before have no public or private part and are not "
                 "on the board until the organiser runs 'ul14 serve rescore SITE --phase "
                 f"{phase.name}'.")
    return text


#: said on every page of a phase whose partition was never recorded (a site of schema 0001)
NO_PARTITION = ("This phase has no recorded public/private partition: the site was made before partitions "
                "existed.")


def rule(phase) -> str:
    return f"Which submission counts: {rule_text(phase)}"


#: what each part is called on the pages
PART_NAMES = {"public": "the public part", "private": "the private part", "whole": "the whole split"}
FINAL = ("scored", "invalid", "failed")
SESSION_COOKIE = "ul14_session"
SESSION_S = 12 * 3600
#: multipart boundaries, part headers and the small fields above the file's own cap
MULTIPART_SLACK = 64 * 1024
REFUSED_STATUS = {"quota": 429, "closed": 403, "size": 413, "phase": 404, "text": 422, "refused": 422,
                  "hidden": 403, "missing": 404}
#: said for a per-pair request on a phase of hidden labels
HIDDEN_PAIRS = ("phase {!r} hides its labels: its results show aggregates only, never a per-pair table "
                "(per-pair feedback is for phases of visible labels)")


class Throttle:
    """Wrong tokens per client address: ``limit`` of them within ``window_s`` and every further
    attempt from that address is refused (429) until the oldest has left the window. In memory,
    per server process; at most ``max_addresses`` remembered (the oldest forgotten first)."""

    def __init__(self, limit: int = 5, window_s: float = 60.0, clock=time.monotonic,
                 max_addresses: int = 10000):
        self.limit, self.window_s, self.clock, self.max_addresses = limit, window_s, clock, max_addresses
        self._failures: OrderedDict[str, list[float]] = OrderedDict()
        self._lock = threading.Lock()

    def _recent(self, addr: str, now: float) -> list[float]:
        kept = [t for t in self._failures.get(addr, ()) if t > now - self.window_s]
        if kept:
            self._failures[addr] = kept
        else:
            self._failures.pop(addr, None)
        return kept

    def wait_s(self, addr: str) -> float:
        """Seconds this address must wait before its next try; 0 when it may try now."""
        with self._lock:
            now = self.clock()
            recent = self._recent(addr, now)
            return 0.0 if len(recent) < self.limit else recent[-self.limit] + self.window_s - now

    def failed(self, addr: str) -> None:
        with self._lock:
            self._failures.setdefault(addr, []).append(self.clock())
            self._failures.move_to_end(addr)
            while len(self._failures) > self.max_addresses:
                self._failures.popitem(last=False)


@dataclass
class Session:
    team_id: int
    csrf: str
    expires: float


class Sessions:
    """Server-side sessions: the cookie holds a random id only (never the token)."""

    def __init__(self, clock=time.time):
        self.clock = clock
        self._by_id: dict[str, Session] = {}
        self._lock = threading.Lock()

    def new(self, team_id: int) -> tuple[str, Session]:
        sid = secrets.token_urlsafe(32)
        session = Session(team_id, secrets.token_urlsafe(32), self.clock() + SESSION_S)
        with self._lock:
            now = self.clock()
            self._by_id = {k: v for k, v in self._by_id.items() if v.expires > now}
            self._by_id[sid] = session
        return sid, session

    def get(self, sid: str | None) -> Session | None:
        with self._lock:
            session = self._by_id.get(sid or "")
        return session if session is not None and session.expires > self.clock() else None

    def drop(self, sid: str | None) -> None:
        with self._lock:
            self._by_id.pop(sid or "", None)


class TooLarge(Exception):
    pass


class Intervals:
    """The 95 % query-bootstrap interval of a scored submission's RDS, computed with the
    leaderboard's own :func:`~ul14tools.leaderboard.tables.rds_interval` from the per-pair
    table of a re-score of the stored file, once per submission and server process (the result
    JSON, byte for byte ``ul14 score``'s, holds no per-pair table). A computation that failed
    (the split unreadable for a while, a database hiccup) is not kept: it is tried again at the
    first request after ``retry_s``."""

    def __init__(self, store, scorer: scoring.Scorer, retry_s: float = 30.0, clock=time.monotonic):
        self.store, self.scorer, self.retry_s, self.clock = store, scorer, retry_s, clock
        self._done: dict[tuple[int, str], tuple[float, float]] = {}
        self._failed: dict[tuple[int, str], float] = {}  # when each failed, to try again after retry_s
        self._lock = threading.Lock()

    def of(self, submission_id: int, part: str) -> tuple[float, float] | None:
        """The interval on one part of the partition (the board shows only the ranking part's)."""
        key = (submission_id, part)
        with self._lock:
            if key in self._done:
                return self._done[key]
            failed = self._failed.get(key)
            if failed is not None and self.clock() - failed < self.retry_s:
                return None
        from ..leaderboard.tables import rds_interval

        try:
            sub = self.store.submission(submission_id)
            truths = self.scorer.truths(self.store.phase_by_id(sub.phase_id))
            report = self.scorer.part_report(truths, self.store.file_path(sub.sha256, sub.suffix), part)
            interval = tuple(float(v) for v in rds_interval(report.per_pair))
        except Exception:  # the split is not on this machine (now): the board shows '-'
            with self._lock:
                self._failed[key] = self.clock()
            return None
        with self._lock:
            self._done[key] = interval
            self._failed.pop(key, None)
        return interval


def _utc(t: float | None, unit: bool = True) -> str:
    """A time as UTC text; ``unit=False`` where the column's heading says UTC."""
    return "" if t is None else time.strftime("%Y-%m-%d %H:%M" + (" UTC" if unit else ""), time.gmtime(t))


def result_view(report) -> dict:
    """What the team page shows of a scored result: the facts ``ul14 score`` prints above its
    tables, and the tables themselves (the same cells, as HTML tables, not Markdown text)."""
    from ..scoring.report import tables

    p = report.protocol
    facts = [("protocol", f"{p.name}: {p.description}"),
             ("data set", f"{report.fingerprint}, {report.queries} queries, {report.pairs} pairs"),
             ("units", f"RDS x 100; MA@K = % of pairs with error {'<=' if p.inclusive else '<'} K metres")]
    return {"facts": facts, "tables": [{"title": t, "head": h, "rows": r} for t, h, r in tables(report)]}


def _client(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def _secure_headers(response: Response) -> Response:
    response.headers["X-Content-Type-Options"] = "nosniff"
    response.headers["Referrer-Policy"] = "no-referrer"
    response.headers["X-Frame-Options"] = "DENY"
    if response.media_type == "text/html":
        response.headers["Content-Security-Policy"] = ("default-src 'none'; style-src 'unsafe-inline'; "
                                                       "form-action 'self'; frame-ancestors 'none'")
    return response


class SecureHeaders:
    """ASGI middleware: every answer, whichever handler made it (plain-text refusals, redirects,
    Starlette's own 404 and 405), carries the headers :func:`_secure_headers` sets, and every
    HTML answer the Content-Security-Policy."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_secured(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {k.lower() for k, _ in headers}
                html = any(k.lower() == b"content-type" and v.startswith(b"text/html") for k, v in headers)
                for key, value in _SECURE_HEADERS + ((_CSP,) if html else ()):
                    if key not in present:
                        headers.append((key, value))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_secured)


_SECURE_HEADERS = ((b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer"),
                   (b"x-frame-options", b"DENY"))
_CSP = (b"content-security-policy",
        b"default-src 'none'; style-src 'unsafe-inline'; form-action 'self'; frame-ancestors 'none'")


def _error(status: int, message: str, headers: dict | None = None) -> JSONResponse:
    return _secure_headers(JSONResponse({"error": message}, status_code=status, headers=headers))


def create_app(site, inline_worker: bool = False, throttle: Throttle | None = None,
               poll_s: float = 0.5) -> Starlette:
    """The app for ``site`` (:func:`~ul14tools.serve.site.open_site`). ``inline_worker``: a
    background thread runs the worker loop while the app runs (one command on a laptop; the
    leases make it safe beside other workers)."""
    from .templates import environment

    store = site.store
    scorer = scoring.Scorer()
    throttle = throttle or Throttle()
    sessions = Sessions()
    intervals = Intervals(store, scorer)
    env = environment()
    stop = threading.Event()
    threads: list[threading.Thread] = []

    def phase_names() -> list[str]:
        from sqlalchemy import select

        from .models import Phase

        with store.Session() as s:
            return list(s.scalars(select(Phase.name).order_by(Phase.id)))

    def render(name: str, status: int = 200, **values) -> HTMLResponse:
        page = env.get_template(name).render(site_name=store.settings()["name"], phases=phase_names(),
                                             **values)
        return _secure_headers(HTMLResponse(page, status_code=status))

    async def team_of_token(request: Request, token: str | None):
        """(team, None) or (None, the refusal)."""
        addr = _client(request)
        wait = throttle.wait_s(addr)
        if wait > 0:
            return None, _error(429, f"too many wrong tokens from this address; try again in {wait:.0f} s",
                                headers={"Retry-After": str(int(wait) + 1)})
        team = await run_in_threadpool(store.team_for_token, token or "")
        if team is None:
            throttle.failed(addr)
            return None, _error(401, "the token is not valid", headers={"WWW-Authenticate": "Bearer"})
        return team, None

    async def api_team(request: Request):
        header = request.headers.get("authorization", "")
        scheme, _, token = header.partition(" ")
        return await team_of_token(request, token.strip() if scheme.lower() == "bearer" else None)

    async def read_capped(request: Request, cap: int) -> None:
        """The body, in chunks, dropped as soon as it passes the cap (413, nothing kept)."""
        limit = cap + MULTIPART_SLACK
        length = request.headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > limit):
            raise TooLarge
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                raise TooLarge
            chunks.append(chunk)
        request._body = b"".join(chunks)  # Starlette's own cache: form() parses these bytes

    async def upload(request: Request, team, fields=None):
        """(status, JSON body) of a submission from a multipart form: file, phase, method, notes."""
        cap = await run_in_threadpool(store.setting_int, "max_upload_bytes")
        if fields is not None:
            return await upload_fields(team, fields, cap)
        try:
            fields = await form_of(request, cap)
        except TooLarge:
            return 413, {"error": f"the upload is larger than this site takes ({cap} bytes)"}
        except (ValueError, HTTPException) as exc:  # Starlette's 400 of a malformed form
            return 400, {"error": f"not a multipart form: {getattr(exc, 'detail', exc)}"}
        try:
            return await upload_fields(team, fields, cap)
        finally:  # the uploaded file's spooled copy, closed now rather than by the collector
            await fields.close()

    async def upload_fields(team, fields, cap: int):
        too_large = (413, {"error": f"the upload is larger than this site takes ({cap} bytes)"})
        file = fields.get("file")
        if not isinstance(file, UploadFile):
            return 422, {"error": "no file: send the predictions as the multipart field 'file'"}
        data = await file.read()
        if len(data) > cap:
            return too_large
        text = {k: fields.get(k) if isinstance(fields.get(k), str) else None for k in ("phase", "method", "notes")}
        try:
            done = await run_in_threadpool(store.submit, team.id, text["phase"] or "test", data,
                                           file.filename or "submission.csv", text["method"], text["notes"],
                                           scorer)
        except Refused as exc:
            return REFUSED_STATUS.get(exc.kind, 422), {"error": str(exc)}
        if done.status == "invalid":
            return 422, {"id": done.id, "status": done.status, "problems": list(done.problems)}
        return 201, {"id": done.id, "status": done.status}

    async def form_of(request: Request, cap: int):
        await read_capped(request, cap)
        return await request.form(max_files=1, max_fields=8)

    def submission_json(view) -> dict:
        """A team's view of its submission: before the reveal "rds" and "result" are the public
        part's, and nothing of the private part or the whole split is in it."""
        visible = store.visible_result(view.id)
        return {"id": view.id, "phase": view.phase, "status": view.status, "filename": view.filename,
                "method": view.method, "notes": view.notes, "problems": list(view.problems),
                "counts_against_quota": view.counts_against_quota, "created_at": view.created_at,
                "part": view.part, "rds": view.rds, "public_rds": view.public_rds,
                "private_rds": view.private_rds, "final": view.chosen,
                "result": json.loads(visible[1]) if visible else None}

    def own(team, submission_id: int):
        return next((v for v in store.submissions_of(team.id) if v.id == submission_id), None)

    # --- the API ------------------------------------------------------------------------------
    async def api_submit(request: Request):
        team, refusal = await api_team(request)
        if refusal:
            return refusal
        status, body = await upload(request, team)
        return _secure_headers(JSONResponse(body, status_code=status))

    async def api_list(request: Request):
        team, refusal = await api_team(request)
        if refusal:
            return refusal
        phase = request.query_params.get("phase")
        def listing():
            return [{k: v for k, v in submission_json(s).items() if k != "result"}
                    for s in store.submissions_of(team.id, phase)]

        return _secure_headers(JSONResponse(await run_in_threadpool(listing)))

    async def api_one(request: Request):
        team, refusal = await api_team(request)
        if refusal:
            return refusal
        view = await run_in_threadpool(own, team, request.path_params["id"])
        if view is None:  # another team's and an unknown id read the same
            return _error(404, "no such submission of this team")
        return _secure_headers(JSONResponse(await run_in_threadpool(submission_json, view)))

    async def api_result(request: Request):
        """The stored result JSON as ``ul14 score --json`` wrote it, byte for byte: of the public
        part before the reveal, of the whole split after (``?part=`` public, private, whole)."""
        team, refusal = await api_team(request)
        if refusal:
            return refusal
        view = await run_in_threadpool(own, team, request.path_params["id"])
        try:
            visible = view and await run_in_threadpool(store.visible_result, view.id,
                                                       request.query_params.get("part"))
        except Refused as exc:
            return _error(REFUSED_STATUS.get(exc.kind, 422), str(exc))
        if not visible:
            return _error(404, "no result of this team's submission")
        return _secure_headers(Response(visible[1].encode("utf-8"), media_type="application/json",
                                        headers={"X-UL14-Part": visible[0]}))

    def pairs_of(team, submission_id: int):
        """(status, CSV text or error line): the per-pair CSV of the team's scored submission, for
        a phase of visible labels only; 403 for a phase of hidden labels, whatever its state."""
        view = own(team, submission_id)
        if view is None:
            return 404, "no such submission of this team"
        phase = store.phase(view.phase)
        if phase.labels_hidden:
            return 403, HIDDEN_PAIRS.format(phase.name)
        if view.status != "scored":
            return 404, f"submission {view.id} is {view.status}: no per-pair table"
        sub = store.submission(view.id)
        try:
            return 200, scorer.pairs_csv(phase, store.file_path(sub.sha256, sub.suffix))
        except scoring.PhaseUnavailable as exc:
            return 503, str(exc)

    def pairs_response(status: int, body: str, submission_id: int) -> Response:
        if status != 200:
            return _error(status, body)
        return _secure_headers(Response(body.encode("utf-8"), media_type="text/csv; charset=utf-8", headers={
            "Content-Disposition": f'attachment; filename="submission-{submission_id}.pairs.csv"'}))

    async def api_pairs(request: Request):
        """The per-pair CSV of ``ul14 score --pairs`` for the submission (visible labels only)."""
        team, refusal = await api_team(request)
        if refusal:
            return refusal
        sid = request.path_params["id"]
        return pairs_response(*await run_in_threadpool(pairs_of, team, sid), sid)

    async def api_final(request: Request):
        """Choose the submission as the team's final one on its phase (rule "chosen")."""
        team, refusal = await api_team(request)
        if refusal:
            return refusal
        sid = request.path_params["id"]
        try:
            at = await run_in_threadpool(store.choose_final, team.id, sid)
        except Refused as exc:
            return _error(REFUSED_STATUS.get(exc.kind, 422), str(exc))
        return _secure_headers(JSONResponse({"id": sid, "final": True, "chosen_at": at}))

    def board_rows(phase_name: str) -> tuple[object, list[dict]]:
        from ..leaderboard.tables import metric_columns
        from ..scoring.report import read_result

        phase = store.phase(phase_name)
        rows = []
        for rank, row in enumerate(store.board(phase_name), 1):  # the ranking part's figures only
            report = read_result(json.loads(store.part_json(row.submission_id, row.part)), "result")
            rows.append({"rank": rank, "team": row.team, "method": row.method, "submitted_at": row.created_at,
                         "interval": intervals.of(row.submission_id, row.part), "summary": report.overall,
                         "columns": metric_columns(report.thresholds), "chosen": row.chosen})
        return phase, rows, store.without_parts(phase.id)

    def api_board(request: Request):
        try:
            phase, rows, unparted = board_rows(request.path_params["phase"])
        except Refused as exc:
            return _error(404, str(exc))
        return _secure_headers(JSONResponse({
            "phase": phase.name, "fingerprint": phase.fingerprint, "rule": rule(phase), "final_rule": phase.final_rule,
            "part": "public" if phase.revealed_at is None else "private", "revealed_at": phase.revealed_at,
            "partitioned": phase.partition_digest is not None, "without_parts": unparted,
            "rows": [{"rank": r["rank"], "team": r["team"], "method": r["method"],
                      "submitted_at": r["submitted_at"], "chosen": r["chosen"], "rds": r["summary"].rds_fraction,
                      "rds_ci95": r["interval"], "ma": {str(k): v for k, v in r["summary"].ma_fraction.items()},
                      "median_error_m": r["summary"].median_error_m
                      if r["summary"].median_error_m != float("inf") else None} for r in rows]}))

    # --- the pages ----------------------------------------------------------------------------
    def session_of(request: Request):
        session = sessions.get(request.cookies.get(SESSION_COOKIE))
        team = None
        if session is not None:
            team = next((t for t in store.teams() if t.id == session.team_id), None)
        return session, team

    def same_origin(request: Request) -> bool:
        """A browser's cross-site POST says where it came from; refuse one from elsewhere."""
        origin = request.headers.get("origin")
        return origin is None or origin == f"{request.url.scheme}://{request.url.netloc}"

    def index(request: Request):
        names = phase_names()
        return RedirectResponse(f"/board/{names[0]}" if names else "/rules", status_code=303)

    def board_page(request: Request):
        from ..leaderboard.tables import CI_HEADING, INTERVAL_NOTE, interval_text, metric_columns

        try:
            phase, rows, unparted = board_rows(request.path_params["phase"])
        except Refused as exc:
            return PlainTextResponse(str(exc), status_code=404)
        columns = rows[0]["columns"] if rows else metric_columns()
        shown = [{"rank": r["rank"], "team": r["team"], "method": r["method"] or "", "chosen": r["chosen"],
                  "submitted": _utc(r["submitted_at"], unit=False), "interval": interval_text(r["interval"]),
                  "cells": [c.text(c.value(r["summary"])) for c in r["columns"]]} for r in rows]
        part = "public" if phase.revealed_at is None else "private"
        return render("board.html", title=f"board: {phase.name}", phase=phase, rule=rule(phase), rows=shown,
                      columns=columns, part=PART_NAMES[part], unparted=unparted,
                      ci_heading=CI_HEADING, interval_note=INTERVAL_NOTE.split(", from")[0])

    def rules_page(request: Request):
        from sqlalchemy import select

        from .models import Phase

        with store.Session() as s:
            phases = list(s.scalars(select(Phase).order_by(Phase.id)))
        rows = [{"name": p.name, "quota_per_day": p.quota_per_day, "quota_total": p.quota_total,
                 "labels_hidden": p.labels_hidden, "fingerprint": p.fingerprint, "rule": rule_text(p),
                 "window": f"{_utc(p.starts_at) or 'now'} to {_utc(p.ends_at) or 'no end set'}"} for p in phases]
        invalid = ("an invalid file uses up a submission" if store.setting_bool("invalid_counts_against_quota")
                   else "an invalid file is answered at once with its problems and does not use up a submission")
        return render("rules.html", title="rules", phase_rows=rows, invalid=invalid)

    def team_page_values(team, session) -> dict:
        from ..scoring.report import read_result

        from .store import _ended

        views = store.submissions_of(team.id)
        phases = {p.name: p for p in store.phases()}
        now = store.clock()
        subs = []
        for v in reversed(views):  # the public part only before the reveal (Store.visible_result)
            visible = store.visible_result(v.id) if v.status == "scored" else None
            phase = phases[v.phase]
            subs.append({"id": v.id, "phase": v.phase, "filename": v.filename, "method": v.method,
                         "final": v.chosen and phase.final_rule == "chosen",
                         "can_choose": (visible is not None and phase.final_rule == "chosen" and not v.chosen
                                        and v.public_rds is not None and not _ended(phase, now)),
                         "pairs": visible is not None and not phase.labels_hidden,
                         "notes": v.notes, "status": v.status, "problems": "\n".join(v.problems),
                         "rds": "" if v.rds is None else f"{100 * v.rds:.2f}", "submitted": _utc(v.created_at, unit=False),
                         "part": PART_NAMES[v.part] if visible else "",
                         "result": result_view(read_result(json.loads(visible[1]), "result")) if visible else None})
        quotas = [{"phase": p, "today": left[0], "total": left[1], "rule": rule_text(phases[p])}
                  for p in phase_names() for left in [store.quota_left(team.id, p)]]
        return {"team": team, "submissions": subs, "quotas": quotas, "csrf": session.csrf}

    def team_page(request: Request):
        session, team = session_of(request)
        if team is None:
            return render("login.html", title="team page", error=None)
        return render("team.html", title="team page", **team_page_values(team, session))

    async def login(request: Request):
        if not same_origin(request):
            return PlainTextResponse("cross-site form refused", status_code=403)
        try:
            await read_capped(request, 0)
            form = await request.form(max_files=0, max_fields=4)
        except (TooLarge, ValueError, HTTPException):
            return PlainTextResponse("not a login form", status_code=400)
        team, refusal = await team_of_token(request, form.get("token") if isinstance(form.get("token"), str) else "")
        if refusal is not None:
            return await run_in_threadpool(render, "login.html", title="team page", status=refusal.status_code,
                                           error=json.loads(refusal.body)["error"])
        sid, _ = sessions.new(team.id)
        response = RedirectResponse("/team", status_code=303)
        response.set_cookie(SESSION_COOKIE, sid, max_age=SESSION_S, httponly=True, samesite="strict",
                            secure=request.url.scheme == "https", path="/")
        return _secure_headers(response)

    def csrf_ok(session, form) -> bool:
        sent = form.get("csrf")
        return isinstance(sent, str) and hmac.compare_digest(sent.encode(), session.csrf.encode())

    async def logout(request: Request):
        session, _ = await run_in_threadpool(session_of, request)
        try:
            await read_capped(request, 0)
            form = await request.form(max_files=0, max_fields=4)
        except (TooLarge, ValueError, HTTPException):
            form = {}
        if session is None or not same_origin(request) or not csrf_ok(session, form):
            return PlainTextResponse("missing or wrong CSRF token", status_code=403)
        sessions.drop(request.cookies.get(SESSION_COOKIE))
        response = RedirectResponse("/team", status_code=303)
        response.delete_cookie(SESSION_COOKIE, path="/")
        return response

    async def final_post(request: Request):
        """The team page's 'count this one' button: the form's submission as the team's final one."""
        session, team = await run_in_threadpool(session_of, request)
        try:
            await read_capped(request, 0)
            form = await request.form(max_files=0, max_fields=4)
        except (TooLarge, ValueError, HTTPException):
            form = {}
        if team is None or not same_origin(request) or not csrf_ok(session, form):
            return PlainTextResponse("missing or wrong CSRF token", status_code=403)
        sid = form.get("submission")
        if not isinstance(sid, str) or not sid.isdigit():
            return PlainTextResponse("no submission id in the form", status_code=400)
        try:
            await run_in_threadpool(store.choose_final, team.id, int(sid))
        except Refused as exc:
            return PlainTextResponse(str(exc), status_code=REFUSED_STATUS.get(exc.kind, 422))
        return RedirectResponse("/team", status_code=303)

    async def team_pairs(request: Request):
        """The per-pair CSV for the team page's link (the session's team; visible labels only)."""
        session, team = await run_in_threadpool(session_of, request)
        if team is None:
            return PlainTextResponse("log in on the team page first", status_code=403)
        sid = request.path_params["id"]
        return pairs_response(*await run_in_threadpool(pairs_of, team, sid), sid)

    def submit_form(session, status=200, message=None, failed=False):
        return render("submit.html", title="submit", status=status, csrf=session.csrf, message=message, failed=failed,
                      cap=f"{store.setting_int('max_upload_bytes') / 2 ** 20:g} MiB")

    def submit_page(request: Request):
        session, team = session_of(request)
        if team is None:
            return RedirectResponse("/team", status_code=303)
        return submit_form(session)

    async def submit_post(request: Request):
        session, team = await run_in_threadpool(session_of, request)
        if team is None or not same_origin(request):
            return PlainTextResponse("log in on the team page first", status_code=403)
        cap = await run_in_threadpool(store.setting_int, "max_upload_bytes")
        try:
            form = await form_of(request, cap)
        except TooLarge:
            return await run_in_threadpool(submit_form, session, 413,
                                           f"the upload is larger than this site takes ({cap} bytes)", True)
        except (ValueError, HTTPException):
            return PlainTextResponse("not a multipart form", status_code=400)
        try:
            if not csrf_ok(session, form):
                return PlainTextResponse("missing or wrong CSRF token", status_code=403)
            status, body = await upload(request, team, form)
        finally:
            await form.close()
        if status == 201:
            return await run_in_threadpool(submit_form, session, 201, f"submission {body['id']} {body['status']}; "
                                           "its result appears on the team page")
        message = "\n".join(body.get("problems") or [body.get("error", "")])
        return await run_in_threadpool(submit_form, session, status, message, True)

    def inline_work():
        """The worker loop until the server stops; a fault it does not handle (a database error
        other than a lost connection) is said on stderr and the loop started again."""
        while not stop.is_set():
            try:
                scoring.work(store, scorer, poll_s=poll_s, stop=stop)
            except Exception as exc:
                print(f"ul14 serve run: the inline worker stopped ({type(exc).__name__}: "
                      f"{str(exc).splitlines()[0] if str(exc) else ''}); starting it again in 5 s",
                      file=sys.stderr, flush=True)
                stop.wait(5)

    def lifespan(app):
        from contextlib import asynccontextmanager

        @asynccontextmanager
        async def span(app):
            if inline_worker:
                worker = threading.Thread(target=inline_work, name="ul14-inline-worker", daemon=True)
                worker.start()
                threads.append(worker)
            yield
            stop.set()
            for t in threads:
                t.join(30)

        return span(app)

    routes = [
        Route("/api/submissions", api_submit, methods=["POST"]),
        Route("/api/submissions", api_list, methods=["GET"]),
        Route("/api/submissions/{id:int}", api_one, methods=["GET"]),
        Route("/api/submissions/{id:int}/result", api_result, methods=["GET"]),
        Route("/api/submissions/{id:int}/pairs", api_pairs, methods=["GET"]),
        Route("/api/submissions/{id:int}/final", api_final, methods=["POST"]),
        Route("/api/board/{phase}", api_board, methods=["GET"]),
        Route("/", index), Route("/board/{phase}", board_page), Route("/rules", rules_page),
        Route("/team", team_page), Route("/login", login, methods=["POST"]),
        Route("/logout", logout, methods=["POST"]), Route("/team/final", final_post, methods=["POST"]),
        Route("/team/pairs/{id:int}", team_pairs, methods=["GET"]),
        Route("/submit", submit_page, methods=["GET"]), Route("/submit", submit_post, methods=["POST"]),
    ]
    app = Starlette(routes=routes, lifespan=lifespan, middleware=[Middleware(SecureHeaders)])
    app.state.throttle, app.state.stop = throttle, stop
    return app
