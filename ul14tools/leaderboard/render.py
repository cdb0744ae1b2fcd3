"""Render a board: README.md (Markdown tables) and a static index.html (sortable tables, MA
curves, example overlays) that opens from disk with no server and no network."""
from __future__ import annotations

import hashlib
import html
import re
import shutil
import tempfile
from pathlib import Path
from urllib.parse import quote

from .. import atomic
from ..outputs import Output, check_outputs
from .board import (Entry, LeaderboardError, board_lock, example_png, load_board, load_entries,
                    readable_slug, reported_rows)

MA_KEYS = ("3", "5", "10", "20", "30", "40", "50")
#: The first line of README.md and index.html: how a re-render knows the files are its own.
MARKER = "<!-- written by ul14 leaderboard render: edit the board's entries, not this file -->"
_MD_ESCAPED = re.compile(r"([\\`|\[\]])")


def written_by_render(path: Path) -> bool:
    """Whether ``path`` starts with this renderer's marker line."""
    try:
        with open(path, "rb") as f:
            first = f.readline(len(MARKER) + 2)
    except OSError:
        return False
    return first.rstrip(b"\r\n") == MARKER.encode()


def md_text(text) -> str:
    """``text`` as literal Markdown inside a table cell or heading: one line (every run of
    white space, newlines included, becomes one space), no HTML (<, >, & escaped), and no
    cell break, link or code span (|, [, ], ` and \\ backslash-escaped)."""
    one_line = " ".join(str(text).split())
    return _MD_ESCAPED.sub(r"\\\1", html.escape(one_line, quote=False))


def _md_row(cells) -> str:
    return "| " + " | ".join(md_text(c) for c in cells) + " |"


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.2f}"


def _sections(board: Path):
    """[(fingerprint, data set name, entries best first)], every file validated."""
    meta = load_board(board)
    entries = load_entries(board)
    out = []
    for fingerprint, info in meta["datasets"].items():
        rows = sorted((e for e in entries if e.fingerprint == fingerprint),
                      key=lambda e: (e.protocol, -e.result["overall"]["rds"], e.method))
        out.append((fingerprint, info["name"], rows))
    return out


def _asset_id(e: Entry) -> str:
    """The entry's id where it is a plain file name, else a readable part and its hash."""
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", e.id):
        return e.id
    digest = hashlib.sha256(e.id.encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return f"{readable_slug(e.id) or 'entry'}-{digest}"


def _examples(sections) -> dict[str, bytes]:
    """{asset file name: PNG bytes} of every entry's example, re-encoded; an entry whose
    example is missing or not an image is refused by its file name."""
    out = {}
    for n, (_, _, rows) in enumerate(sections):
        for e in rows:
            if e.example:
                out[_example_asset(n, e)] = example_png(e.path.parent / e.example, f"example of {e.path}")
    return out


def _example_asset(section: int, e: Entry) -> str:
    return f"section{section}-example-{_asset_id(e)}.png"


def _row_cells(e: Entry) -> list[str]:
    o = e.result["overall"]
    about = "; ".join(x for x in (e.notes, e.paper, e.url) if x)
    return [e.method, e.protocol, _pct(o["rds"])] + [_pct(o["ma"].get(k)) for k in MA_KEYS] + \
        [_pct(o.get("coverage", 1.0)), e.added, about]


HEAD = ["method", "protocol", "RDS"] + [f"MA@{k}" for k in MA_KEYS] + ["coverage", "added", "notes"]


def _scales(e: Entry) -> list[str]:
    return sorted(e.result["by_map_size"], key=float)


def to_markdown(board: Path) -> str:
    """The board as Markdown tables."""
    return _markdown(_sections(Path(board)))


def _markdown(sections) -> str:
    lines = [MARKER, "# Leaderboard", "",
             "RDS x 100, MA@K in % (share of pairs within K metres). Rendered by "
             "`ul14 leaderboard render`; every row is a validated `ul14 score` result.", ""]
    for fingerprint, name, rows in sections:
        lines += [f"## {md_text(name)}", "", f"Data set `{fingerprint}`.", "",
                  _md_row(HEAD), "|" + "---|" * len(HEAD)]
        lines += [_md_row(_row_cells(e)) for e in rows]
        if rows:
            scales = _scales(rows[0])
            lines += ["", "RDS per map size:", "", _md_row(["method", "protocol"] + scales),
                      "|" + "---|" * (len(scales) + 2)]
            for e in rows:
                cells = [_pct(e.result["by_map_size"].get(s, {}).get("rds")) for s in scales]
                lines.append(_md_row([e.method, e.protocol] + cells))
        lines.append("")
    rep = reported_rows()
    lines += ["## Reported on UL14 (not reproduced here)", "", f"{rep['source']}; {rep['dataset']}.",
              "These figures are quoted, not measured by this toolkit, and are kept apart from the "
              "rows above.", "", "| method | source | RDS | " + " | ".join(f"MA@{k}" for k in MA_KEYS) + " |",
              "|" + "---|" * (3 + len(MA_KEYS))]
    for r in rep["rows"]:
        lines.append(_md_row([r["method"], r["table"], _pct(r["rds"])]
                             + [_pct(r["ma"].get(k)) for k in MA_KEYS]))
    return "\n".join(lines) + "\n"


def _plot_curves(path: Path, series, title: str) -> None:
    """series: [(label, {threshold key: fraction})] -> MA-versus-threshold lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=90)
    for label, ma in series:
        ks = sorted((float(k), v) for k, v in ma.items())
        if ks:
            ax.plot([k for k, _ in ks], [100 * v for _, v in ks], marker="o", ms=3, label=label)
    ax.set_xlabel("threshold K (m)")
    ax.set_ylabel("MA@K (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _plot_scales(path: Path, rows: list[Entry], title: str) -> None:
    """Small multiples: one panel per map size, one MA curve per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scales = _scales(rows[0])
    cols = 4
    nrows = -(-len(scales) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(12, 2.6 * nrows), dpi=80, squeeze=False,
                             sharex=True, sharey=True)
    for ax, scale in zip(axes.flat, scales):
        for e in rows:
            ma = e.result["by_map_size"].get(scale, {}).get("ma", {})
            ks = sorted((float(k), v) for k, v in ma.items())
            ax.plot([k for k, _ in ks], [100 * v for _, v in ks], marker=".", label=f"{e.method} ({e.protocol})")
        ax.set_title(f"map size {scale}", fontsize=9)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(scales):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.supxlabel("threshold K (m)", fontsize=9)
    fig.supylabel("MA@K (%)", fontsize=9)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


_SCRIPT = """
function sortTable(th) {
  const table = th.closest('table'), body = table.tBodies[0];
  const i = Array.from(th.parentNode.children).indexOf(th);
  const dir = th.dataset.dir === 'desc' ? 1 : -1; th.dataset.dir = dir === 1 ? 'asc' : 'desc';
  const val = r => { const t = r.children[i].textContent; const n = parseFloat(t); return isNaN(n) ? t : n; };
  Array.from(body.rows).sort((a, b) => { const x = val(a), y = val(b);
    return (x > y ? 1 : x < y ? -1 : 0) * dir; }).forEach(r => body.appendChild(r));
}
function countImages() {
  const imgs = Array.from(document.images);
  const loaded = imgs.filter(i => i.complete && i.naturalWidth > 0).length;
  document.body.dataset.images = imgs.length; document.body.dataset.imagesLoaded = loaded;
}
window.addEventListener('load', countImages);
"""

_STYLE = """
body { font-family: sans-serif; margin: 2em; max-width: 1300px; }
table { border-collapse: collapse; margin: 1em 0; font-size: 14px; }
th, td { border: 1px solid #ccc; padding: 4px 8px; text-align: right; }
th { background: #eee; cursor: pointer; } td:first-child, th:first-child { text-align: left; }
img { max-width: 100%; } code { font-size: 12px; } .reported { color: #555; }
"""


def _html_table(cls: str, head: list[str], rows: list[list[str]]) -> str:
    th = "".join(f'<th onclick="sortTable(this)">{html.escape(h)}</th>' for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>'


ASSETS = "assets"
ASSETS_MARKER = ".written-by-ul14-leaderboard-render"


def _check_out(board: Path, out: Path, overwrite: bool) -> None:
    """Refuse, before anything is written, to replace a README.md or index.html that this
    renderer did not write (unless ``overwrite``), or any assets folder not its own."""
    final_assets = out / ASSETS
    check_outputs([Output(out / "README.md", ours=written_by_render),
                   Output(out / "index.html", ours=written_by_render),
                   Output(final_assets, folder=True)],
                  inputs=[board / "board.json", board / "entries"], overwrite=overwrite)
    if final_assets.exists() and not (final_assets / ASSETS_MARKER).exists():
        # --overwrite replaces files, never a whole folder of someone else's files.
        raise LeaderboardError([f"{final_assets}: exists and was not written by 'ul14 leaderboard render'; "
                                "choose another --out"])


def render(board: Path, out: Path | None = None, overwrite: bool = False) -> tuple[Path, Path]:
    """Write README.md, index.html and assets/ into ``out`` (default: the board itself).

    Every entry is validated and every example decoded before anything is written; the page
    is rendered into a temporary folder first and swapped in at the end, so a failure leaves
    the previous page intact. Files this renderer wrote are replaced without ``overwrite``;
    an ``assets`` folder that it did not write is never touched."""
    board = Path(board)
    out = Path(out) if out is not None else board
    _check_out(board, out, overwrite)
    with board_lock(board, shared=True, create=False):  # a snapshot between two adds
        sections = _sections(board)
        examples = _examples(sections)
    out.mkdir(parents=True, exist_ok=True)
    final_assets = out / ASSETS
    staging = Path(tempfile.mkdtemp(prefix=".render-", dir=out))
    try:
        index_html = _render_into(sections, examples, staging / ASSETS)
        readme_md = _markdown(sections)
        (staging / ASSETS / ASSETS_MARKER).write_text("rendered by ul14 leaderboard render\n")
        old = None
        if final_assets.exists():
            old = staging / "old-assets"
            final_assets.rename(old)
        (staging / ASSETS).rename(final_assets)
        atomic.write_text(out / "index.html", index_html)
        atomic.write_text(out / "README.md", readme_md)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out / "README.md", out / "index.html"


def _img(src: str, alt: str) -> str:
    return f"<img alt='{html.escape(alt)}' src='{html.escape(quote(f'{ASSETS}/{src}'))}'>"


def _render_into(sections, examples: dict[str, bytes], assets: Path) -> str:
    """The index.html text; plots and examples are written into ``assets``."""
    assets.mkdir(parents=True)
    parts = [MARKER,
             f"<!doctype html><html><head><meta charset='utf-8'><title>ul14tools leaderboard</title>"
             f"<style>{_STYLE}</style><script>{_SCRIPT}</script></head><body>",
             "<h1>Leaderboard</h1><p>RDS x 100 and MA@K in %. Click a column to sort.</p>"]
    for n, (fingerprint, name, rows) in enumerate(sections):
        parts.append(f"<h2>{html.escape(name)}</h2><p>Data set <code>{fingerprint}</code></p>")
        parts.append(_html_table("entries", HEAD, [_row_cells(e) for e in rows]))
        if not rows:
            continue
        scales = _scales(rows[0])
        parts.append("<h3>RDS per map size</h3>")
        parts.append(_html_table("scales", ["method", "protocol"] + scales,
                                 [[e.method, e.protocol] + [_pct(e.result["by_map_size"].get(s, {}).get("rds"))
                                                            for s in scales] for e in rows]))
        curves = assets / f"section{n}-ma.png"
        _plot_curves(curves, [(f"{e.method} ({e.protocol})", e.result["overall"]["ma"]) for e in rows],
                     f"MA versus threshold: {name}")
        per_scale = assets / f"section{n}-ma-per-scale.png"
        _plot_scales(per_scale, rows, f"MA versus threshold per map size: {name}")
        parts.append(f"<h3>MA versus threshold</h3>{_img(curves.name, 'MA curves')}")
        parts.append(f"<h3>Per map size</h3>{_img(per_scale.name, 'MA curves per map size')}")
        with_examples = [e for e in rows if e.example]
        if with_examples:
            parts.append("<h3>Examples</h3><p>Red: true position; blue: prediction.</p>")
        for e in with_examples:
            target = _example_asset(n, e)
            atomic.write_bytes(assets / target, examples[target])
            parts.append(f"<h4>{html.escape(e.method)}</h4>{_img(target, f'example {e.method}')}")
    rep = reported_rows()
    parts.append("<h2>Reported on UL14 (not reproduced here)</h2>"
                 f"<p class='reported'>{html.escape(rep['source'])}; {html.escape(rep['dataset'])}. "
                 "Quoted figures, kept apart from the rows measured above.</p>")
    parts.append(_html_table("reported", ["method", "source", "RDS"] + [f"MA@{k}" for k in MA_KEYS],
                             [[r["method"], r["table"], _pct(r["rds"])] + [_pct(r["ma"].get(k)) for k in MA_KEYS]
                              for r in rep["rows"]]))
    reported_png = assets / "reported-ma.png"
    _plot_curves(reported_png, [(r["method"], r["ma"]) for r in rep["rows"] if len(r["ma"]) > 2],
                 "Reported MA versus threshold (UL14, WAMF-FPI paper)")
    parts.append(_img(reported_png.name, "reported MA curves"))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
