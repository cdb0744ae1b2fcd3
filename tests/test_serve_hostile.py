"""The server against what a hostile or careless client sends (issue 19's adversarial list):
huge multipart headers, too many parts, a slow upload, a gzip bomb, names in every script and
with invisible characters. Each over real HTTP on 127.0.0.1 (the server of tests/test_serve_web.py),
on SQLite and PostgreSQL; each ends with the server still answering and nothing half-stored."""
from __future__ import annotations

import os
import socket
import time
import zlib

import pytest

if not os.environ.get("CI"):  # CI installs the serve extra: there a missing one fails
    pytest.importorskip("sqlalchemy")
    pytest.importorskip("starlette")
import httpx  # noqa: E402

from test_serve_store import _predictions, backend, pg_cluster  # noqa: E402,F401
from test_serve_web import _stored_files, _wait_scored, server, web_site  # noqa: E402,F401
from ul14tools.serve.store import Refused, clean_text  # noqa: E402

pytestmark = pytest.mark.filterwarnings("error::ResourceWarning",
                                        "error::pytest.PytestUnraisableExceptionWarning")

BOUNDARY = "b0undary"


def _multipart(parts: list[tuple[str, str, bytes]]) -> bytes:
    """A multipart body by hand (a client library would refuse to send the malformed ones):
    each part (its Content-Disposition value, extra header lines, body)."""
    out = b""
    for disposition, extra, body in parts:
        out += (f"--{BOUNDARY}\r\nContent-Disposition: {disposition}\r\n{extra}\r\n").encode() + body + b"\r\n"
    return out + f"--{BOUNDARY}--\r\n".encode()


def _post_raw(server, token: str, body: bytes, **headers) -> httpx.Response:
    return httpx.post(f"{server.url}/api/submissions", content=body, timeout=120,
                      headers={"Authorization": f"Bearer {token}",
                               "Content-Type": f"multipart/form-data; boundary={BOUNDARY}", **headers})


def _error_of(answer: httpx.Response) -> str:
    """The API's one-line error of a refusal (a JSON object with ``error``)."""
    assert answer.headers.get("content-type", "").startswith("application/json"), answer.text[:300]
    return answer.json()["error"]


def _alive_and_empty(server, token: str) -> None:
    """The server still answers, and the team has no submission and no file on disk."""
    assert httpx.get(f"{server.url}/rules", timeout=30).status_code == 200
    with server.client(token) as c:
        assert c.get("/api/submissions").json() == []
    assert _stored_files(server.site) == []


def _server_peak_rss_kib(server) -> int:
    with open(f"/proc/{server.proc.pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))


def test_a_multipart_part_with_a_4_mib_header_is_refused_and_the_server_goes_on(server, small_truth):
    token = server.team("A")
    huge_name = "x" * (4 << 20) + ".csv"
    body = _multipart([(f'form-data; name="file"; filename="{huge_name}"', "", _predictions(small_truth))])
    answer = _post_raw(server, token, body)
    assert answer.status_code in (400, 413, 422) and _error_of(answer), (answer.status_code, answer.text[:300])
    many_headers = "".join(f"X-H{i}: {'v' * 100}\r\n" for i in range(20_000))
    body = _multipart([('form-data; name="file"; filename="p.csv"', many_headers, _predictions(small_truth))])
    answer = _post_raw(server, token, body)
    assert answer.status_code in (400, 413, 422) and _error_of(answer), (answer.status_code, answer.text[:300])
    _alive_and_empty(server, token)


def test_a_form_of_thousands_of_parts_is_refused(server, small_truth):
    token = server.team("A")
    parts = [(f'form-data; name="f{i}"', "", b"v") for i in range(5000)]
    parts.append(('form-data; name="file"; filename="p.csv"', "", _predictions(small_truth)))
    answer = _post_raw(server, token, _multipart(parts))
    assert answer.status_code == 400 and "multipart" in _error_of(answer)
    _alive_and_empty(server, token)


def test_a_slow_upload_does_not_hold_up_other_teams(server, small_truth):
    """A client that sends its body a few bytes at a time: meanwhile pages answer and another
    team's submission is scored; the slow one, cut off, leaves nothing behind."""
    slow_token, token = server.team("Slow"), server.team("Quick")
    body = _multipart([('form-data; name="file"; filename="p.csv"', "", _predictions(small_truth))])
    head = (f"POST /api/submissions HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {slow_token}\r\n"
            f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\nContent-Length: {len(body)}\r\n\r\n")
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as slow:
        slow.sendall(head.encode())
        sent = 0
        for _ in range(10):  # about 2 s of trickle before and while the other team submits
            slow.sendall(body[sent:sent + 7])
            sent += 7
            time.sleep(0.1)
        with server.client(token) as c:
            assert c.get("/board/test").status_code == 200
            sid = c.post("/api/submissions", files={"file": ("p.csv", _predictions(small_truth))}).json()["id"]
            for _ in range(10):
                slow.sendall(body[sent:sent + 7])
                sent += 7
                time.sleep(0.1)
            assert _wait_scored(c, sid)["status"] == "scored"
        assert sent < len(body)  # cut off half-way
    time.sleep(0.5)
    with server.client(slow_token) as c:
        assert c.get("/api/submissions").json() == []
    assert len(_stored_files(server.site)) == 1  # the quick team's file only


def test_a_gzip_bomb_is_never_inflated(server, small_truth):
    """1 GiB of zeros gzipped (about 1 MiB), sent as the file with Content-Encoding: gzip and
    as a .csv.gz: the server stores and reads the bytes it got, never inflates them; the file
    is answered as invalid, and the server's peak memory stays far below the inflated size."""
    token = server.team("A")
    packer = zlib.compressobj(9, zlib.DEFLATED, 31)  # 31: the gzip container
    zeros = bytes(1 << 24)
    bomb = b"".join(packer.compress(zeros) for _ in range(64)) + packer.flush()
    assert len(bomb) < 2 << 20
    before = _server_peak_rss_kib(server)
    body = _multipart([('form-data; name="file"; filename="p.csv"', "Content-Type: text/csv\r\n", bomb)])
    as_encoding = _post_raw(server, token, body, **{"Content-Encoding": "gzip"})
    with server.client(token) as c:
        as_file = c.post("/api/submissions", files={"file": ("p.csv.gz", bomb)})
    for answer in (as_encoding, as_file):
        assert answer.status_code in (400, 422), answer.text
    assert _server_peak_rss_kib(server) - before < 200 * 1024  # KiB: far below the 1 GiB inflated
    assert httpx.get(f"{server.url}/rules", timeout=30).status_code == 200
    for stored in _stored_files(server.site):  # whatever was kept is the compressed bytes
        assert stored.stat().st_size <= len(bomb)


@pytest.mark.parametrize("name", ["Équipe à Zürich", "東京大学チーム", "فريق", "Команда", "🚁 drones"])
def test_names_in_any_script_are_kept_and_shown_escaped(server, small_truth, name):
    token = server.team(name)
    with server.client(token) as c:
        made = c.post("/api/submissions", data={"method": f"{name} v2", "notes": f"{name}\nline 2"},
                      files={"file": (f"{name}.csv", _predictions(small_truth))}).json()
        done = _wait_scored(c, made["id"])
    assert done["status"] == "scored" and done["method"] == f"{name} v2" and done["filename"] == f"{name}.csv"
    assert done["notes"] == f"{name}\nline 2"
    board = httpx.get(f"{server.url}/board/test", timeout=30).text
    assert name in board and f"{name} v2" in board
    assert [p.name for p in _stored_files(server.site)][0].split(".")[0].isalnum()  # the hash, not the name


def test_names_that_look_the_same_are_the_same_over_http(server, small_truth):
    """A bidi override, a zero-width space, extra blanks or a decomposed accent make no second
    team or method that looks like the first; control characters are refused with 422."""
    server.team("Team A")
    for twin in ("Team A\u200b", " Team  A ", "\u202eTeam A"):
        with pytest.raises(Refused, match="exists already"):
            server.site.store.add_team(twin)
    token = server.team("Cafe\u0301")
    assert server.site.store.team_for_token(token).name == "Café"
    with server.client(token) as c:
        made = c.post("/api/submissions", data={"method": "m\u200b1 \u202e"},
                      files={"file": ("p.csv", _predictions(small_truth))}).json()
        assert _wait_scored(c, made["id"])["method"] == "m1"
        refused = c.post("/api/submissions", data={"method": "m\x001"},
                         files={"file": ("p.csv", _predictions(small_truth))})
        assert refused.status_code == 422 and "control characters" in refused.json()["error"]
        invisible_only = c.post("/api/submissions", data={"method": "\u200b\u202e"},
                                files={"file": ("p.csv", _predictions(small_truth))})
        assert invisible_only.status_code == 201  # a method of nothing visible is no method
    board = httpx.get(f"{server.url}/board/test", timeout=30).text
    assert "\u202e" not in board and "\u200b" not in board


@pytest.mark.parametrize("raw, kept", [("ok", "ok"), ("ok\u200b", "ok"), ("ok ", "ok"), ("o\u0301k", "ók"),
                                       ("a\u202eb", "ab"), ("a \u00a0  b", "a b"), ("\u200b", None), ("  ", None)])
def test_a_name_is_kept_by_the_board_s_rule(raw, kept):
    assert clean_text(raw, "method", 200) == kept


def test_a_name_with_a_newline_or_nul_is_refused():
    for raw in ("a\nb", "a\x00b", "a\tb"):
        with pytest.raises(Refused, match="control characters"):
            clean_text(raw, "method", 200)


def test_notes_keep_their_lines_and_lose_invisible_characters():
    assert clean_text(" line 1\n\tline 2\u200b ", "notes", 2000) == "line 1\n\tline 2"
    with pytest.raises(Refused, match="control characters"):
        clean_text("bell\x07", "notes", 2000)
