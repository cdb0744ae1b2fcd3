"""``ul14 serve export`` and ``ul14 serve init --from``: a site as one self-contained JSON file
(docs/serve.md, "Backups and archiving").

The dump holds every row of every table (same ids), the site's submitted files base64-encoded
with their sha256, the schema revision and the export's time. Token hashes travel, tokens do
not (none is stored): a team's old token works on the imported site. A job being scored is
written as queued (its lease would name a worker of the old site), so it is scored again there.
The files are read and the dump is built in memory: :data:`MAX_FILES_BYTES` bounds them."""
from __future__ import annotations

import base64
import binascii
import hashlib
import json
import re
import time
from pathlib import Path

from sqlalchemy import select, text

from . import db
from .models import Base

FORMAT = "ul14tools-serve-export/1"
#: the submitted files a dump may hold in all, and the largest dump read (base64 adds a third)
MAX_FILES_BYTES = 1 << 30
MAX_DUMP_BYTES = 2 << 30
SUFFIXES = (".csv", ".jsonl", ".json")
_SHA = re.compile(r"[0-9a-f]{64}")


def _tables():
    return Base.metadata.sorted_tables  # parents first: rows are inserted in this order


def _snapshot_rows(conn) -> dict[str, list[dict]]:
    tables = {}
    for table in _tables():
        pk = list(table.primary_key.columns)
        rows = [dict(r._mapping) for r in conn.execute(select(table).order_by(*pk))]
        tables[table.name] = rows
    for job in tables["job"]:  # an open lease belongs to a worker of this site, not the new one
        if not job["done"] and job["lease_id"] is not None:
            # handed back, as a stopped worker hands it back: the claim's attempt not counted, so
            # that exports taken mid-scoring cannot use up a good file's attempts
            job.update(worker_id=None, lease_id=None, lease_expires_at=None,
                       attempts=max(job["attempts"] - 1, 0))
    for sub in tables["submission"]:
        if sub["status"] == "scoring":
            sub["status"] = "queued"
    return tables


def dump(site) -> dict:
    """The export of ``site`` as a JSON-ready dict; refused (ValueError) when a submitted file is
    missing, differs from its sha256, or the files exceed :data:`MAX_FILES_BYTES`."""
    engine = site.store.engine
    conn = engine.connect()
    try:
        if engine.dialect.name == "postgresql":  # every table read from one snapshot
            conn = conn.execution_options(isolation_level="REPEATABLE READ")
        with conn.begin():
            tables = _snapshot_rows(conn)
    finally:
        conn.close()
    files, total = [], 0
    for sha, suffix in sorted({(s["sha256"], s["suffix"]) for s in tables["submission"]}):
        path = site.store.file_path(sha, suffix)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ValueError(f"{path}: a submitted file cannot be read ({exc.strerror}); the site's "
                             "files/ is incomplete, nothing was exported") from None
        if hashlib.sha256(data).hexdigest() != sha:
            raise ValueError(f"{path}: the file's sha256 differs from its name (damaged); nothing was exported")
        total += len(data)
        if total > MAX_FILES_BYTES:
            raise ValueError(f"the site's files exceed {MAX_FILES_BYTES >> 20} MiB, the most one export "
                             "holds; archive SITE/files and the database separately")
        files.append({"sha256": sha, "suffix": suffix, "size": len(data),
                      "base64": base64.b64encode(data).decode("ascii")})
    return {"format": FORMAT, "schema": db.current_revision(engine), "exported_at": time.time(),
            "tables": tables, "files": files}


def write(site, out) -> dict:
    """Write the export to ``out`` atomically (the caller has run the output guard)."""
    from .. import atomic

    doc = dump(site)
    # 0600, as site.toml: the dump holds every team's file and the token hashes
    with atomic.atomic_path(out, mode=0o600) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1, sort_keys=True, allow_nan=False)
            f.write("\n")
    return doc


# --- reading a dump -----------------------------------------------------------------------------

def _fits(column, value):
    """``value`` as the column stores it, or raise TypeError."""
    if value is None:
        if column.nullable and not column.primary_key:
            return None
        raise TypeError("null where a value is required")
    kind = column.type.python_type
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(value, str):
        length = getattr(column.type, "length", None)
        if length is None or len(value) <= length:
            return value
        raise TypeError(f"longer than {length} characters")
    raise TypeError(f"{type(value).__name__} where {kind.__name__} is stored")


def read(path) -> tuple[dict[str, list[dict]], dict[tuple[str, str], bytes]]:
    """The rows and files of the dump at ``path``, checked; a ValueError in one line naming the
    file and what is wrong otherwise."""
    path = Path(path)

    def bad(why: str) -> ValueError:
        return ValueError(f"{path}: {why}; nothing was created")

    try:
        size = path.stat().st_size
        if size > MAX_DUMP_BYTES:
            raise bad(f"{size} bytes, more than the {MAX_DUMP_BYTES >> 20} MiB a dump may have")
        doc = json.loads(path.read_bytes())
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise bad("not a ul14 serve export (not UTF-8 JSON)") from None
    except json.JSONDecodeError as exc:
        raise bad(f"not a ul14 serve export: not valid JSON ({exc.msg} at byte {exc.pos}; truncated?)") from None
    if not isinstance(doc, dict) or "format" not in doc:
        raise bad(f"not a ul14 serve export (no \"format\": {FORMAT!r})")
    if doc["format"] != FORMAT:
        raise bad(f"format {doc['format']!r}, this ul14tools reads {FORMAT!r}")
    head = db.head_revision()
    if doc.get("schema") != head:
        raise bad(f"exported at schema revision {doc.get('schema')!r}, this ul14tools has {head}; import "
                  "it with the ul14tools version that exported it")
    tables = doc.get("tables")
    names = [t.name for t in _tables()]
    if not isinstance(tables, dict) or sorted(tables) != sorted(names):
        got = sorted(tables) if isinstance(tables, dict) else type(tables).__name__
        raise bad(f"\"tables\" must name the tables {', '.join(sorted(names))} (has {got})")
    rows = {}
    for table in _tables():
        columns = {c.name: c for c in table.columns}
        listed = tables[table.name]
        if not isinstance(listed, list):
            raise bad(f"tables.{table.name} is not a list")
        rows[table.name] = []
        for i, row in enumerate(listed):
            where = f"tables.{table.name}[{i}]"
            if not isinstance(row, dict) or set(row) != set(columns):
                got = sorted(row) if isinstance(row, dict) else type(row).__name__
                raise bad(f"{where} must have the columns {', '.join(columns)} (has {got})")
            try:
                rows[table.name].append({k: _fits(columns[k], v) for k, v in row.items()})
            except TypeError as exc:
                raise bad(f"{where}: a column is {exc}") from None
    if not any(r["key"] == "name" for r in rows["site_setting"]):
        raise bad("no site_setting 'name' (the challenge's name)")
    files = {}
    listed = doc.get("files")
    if not isinstance(listed, list):
        raise bad("\"files\" is not a list")
    for i, entry in enumerate(listed):
        where = f"files[{i}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str) \
                or not _SHA.fullmatch(entry["sha256"]) or entry.get("suffix") not in SUFFIXES \
                or not isinstance(entry.get("base64"), str):
            raise bad(f"{where} must have a sha256 (64 hex digits), a suffix ({', '.join(SUFFIXES)}) "
                      "and base64")
        try:
            data = base64.b64decode(entry["base64"], validate=True)
        except (binascii.Error, ValueError):
            raise bad(f"{where} ({entry['sha256']}): base64 is not valid") from None
        if hashlib.sha256(data).hexdigest() != entry["sha256"]:
            raise bad(f"{where}: the file's sha256 is {hashlib.sha256(data).hexdigest()}, not "
                      f"{entry['sha256']} (damaged)")
        files[(entry["sha256"], entry["suffix"])] = data
    for sub in rows["submission"]:
        if (sub["sha256"], sub["suffix"]) not in files:
            raise bad(f"submission {sub['id']}'s file {sub['sha256']}{sub['suffix']} is not in \"files\"")
    return rows, files


def insert(conn, rows: dict[str, list[dict]]) -> None:
    """Insert the rows with their ids; PostgreSQL's id sequences then continue after them."""
    for table in _tables():
        if rows[table.name]:
            conn.execute(table.insert(), rows[table.name])
    if conn.dialect.name == "postgresql":
        for table in _tables():
            if "id" in table.c and table.c.id.primary_key:
                conn.execute(text(f"SELECT setval(pg_get_serial_sequence('{table.name}', 'id'), "
                                  f"COALESCE(MAX(id), 0) + 1, false) FROM {table.name}"))
