"""The server's pages (Jinja2, autoescape on: every value put in a page is escaped; links are
made only from http(s) URLs by :func:`ul14tools.leaderboard.tables.safe_url`). The style is
the static leaderboard's, so that the server and an archived board look alike."""
from __future__ import annotations

from jinja2 import DictLoader, Environment, StrictUndefined
from markupsafe import Markup, escape

from ..leaderboard.pages import _STYLE
from ..leaderboard.tables import safe_url

BASE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{{ title }} - {{ site_name }}</title><style>{{ style|safe }}
form.inline { display: inline; } label { display: block; margin: 8px 0 2px; font-weight: 600; }
input[type=text], input[type=password], textarea, select { font: inherit; padding: 4px 6px; min-width: 28em; }
button { font: inherit; padding: 4px 14px; margin-top: 10px; }
.problems { color: #8a1c1c; white-space: pre-wrap; }
section.result { margin-top: 28px; } section.result h4 { margin: 16px 0 6px; }
</style></head><body><main>
<nav class="toc crumbs"><b>{{ site_name }}</b> &nbsp;
{% for p in phases %}<a href="/board/{{ p|urlencode }}">board: {{ p }}</a>{% endfor %}
<a href="/team">team page</a><a href="/submit">submit</a><a href="/rules">rules</a></nav>
{% block body %}{% endblock %}
</main></body></html>
"""

BOARD = """{% extends "base.html" %}{% block body %}
<h1>{{ phase.name }}</h1>
<p class="lead">{{ rule }}</p>
{% if unparted %}<p class="problems">{{ unparted }} scored submission{{ "s" if unparted != 1 }} of this phase
{{ "have" if unparted != 1 else "has" }} no public or private part (scored before the site had a partition) and
{{ "are" if unparted != 1 else "is" }} not on this board until the organiser runs
<code>ul14 serve rescore SITE --phase {{ phase.name }}</code>.</p>{% endif %}
<p class="meta">Split fingerprint <code>{{ phase.fingerprint }}</code>{% if phase.labels_hidden %};
labels hidden: only aggregates are shown{% endif %}. The figures are of {{ part }}. {{ interval_note }}.</p>
<div class="scroll"><table class="entries"><thead><tr>
<th class="num">#</th><th>Team</th><th>Method</th>
{% for c in columns %}<th class="num" title="{{ c.hint }}">{{ c.heading }}</th>{% if loop.first %}<th class="num">{{ ci_heading }}</th>{% endif %}{% endfor %}
<th>Submitted (UTC)</th></tr></thead><tbody>
{% for r in rows %}<tr><td class="rank num">{{ r.rank }}</td><td>{{ r.team }}</td><td class="method">{{ r.method }}{% if r.chosen %} <small>(chosen by the team)</small>{% endif %}</td>
{% for v in r.cells %}<td class="num">{{ v }}</td>{% if loop.first %}<td class="num ci">{{ r.interval }}</td>{% endif %}{% endfor %}
<td>{{ r.submitted }}</td></tr>
{% else %}<tr><td colspan="{{ columns|length + 5 }}" class="na">no scored submission yet</td></tr>{% endfor %}
</tbody></table></div>
{% endblock %}"""

LOGIN = """{% extends "base.html" %}{% block body %}
<h1>Team page</h1>
{% if error %}<p class="problems">{{ error }}</p>{% endif %}
<form method="post" action="/login" class="box"><label for="token">Team token</label>
<input type="password" id="token" name="token" autocomplete="off">
<br><button type="submit">Log in</button></form>
<p class="meta">The token is checked once; the browser then holds a session cookie (HttpOnly, SameSite=Strict).</p>
{% endblock %}"""

TEAM = """{% extends "base.html" %}{% block body %}
<h1>{{ team.name }}</h1>
<form method="post" action="/logout" class="inline"><input type="hidden" name="csrf" value="{{ csrf }}">
<button type="submit">Log out</button></form>
{% for q in quotas %}<p class="meta">Phase {{ q.phase }}: {{ q.today }} submissions left today, {{ q.total }} in all.
Which submission counts: {{ q.rule }}</p>{% endfor %}
<div class="scroll"><table><thead><tr><th class="num">id</th><th>Phase</th><th>File</th><th>Method</th><th>Notes</th>
<th>Status</th><th class="num">RDS</th><th>Scored on</th><th>Submitted (UTC)</th><th>Final</th></tr></thead><tbody>
{% for s in submissions %}<tr><td class="num">{{ s.id }}</td><td>{{ s.phase }}</td><td>{{ s.filename }}</td>
<td class="method">{{ s.method or "" }}</td><td class="notes">{{ s.notes|link }}</td><td>{{ s.status }}</td>
<td class="num">{{ s.rds }}</td><td>{{ s.part }}{% if s.pairs %} <a href="/team/pairs/{{ s.id }}">per-pair CSV</a>{% endif %}</td><td>{{ s.submitted }}</td>
<td>{% if s.final %}<b>chosen: counts</b>{% elif s.can_choose %}<form method="post" action="/team/final" class="inline">
<input type="hidden" name="csrf" value="{{ csrf }}"><input type="hidden" name="submission" value="{{ s.id }}">
<button type="submit">count this one</button></form>{% endif %}</td></tr>
{% if s.problems %}<tr><td></td><td colspan="9" class="problems">{{ s.problems }}</td></tr>{% endif %}
{% else %}<tr><td colspan="10" class="na">no submissions yet</td></tr>{% endfor %}
</tbody></table></div>
{% for s in submissions if s.result %}<section class="result"><h3>Submission {{ s.id }}{% if s.method %}: {{ s.method }}{% endif %}, on {{ s.part }}</h3>
<dl class="facts">{% for k, v in s.result.facts %}<dt>{{ k }}</dt><dd>{{ v }}</dd>{% endfor %}</dl>
{% for t in s.result.tables %}<h4>{{ t.title }}</h4><div class="scroll"><table><thead><tr>
{% for h in t.head %}<th{% if not loop.first %} class="num"{% endif %}>{{ h }}</th>{% endfor %}</tr></thead><tbody>
{% for row in t.rows %}<tr>{% for c in row %}<td{% if not loop.first %} class="num"{% endif %}>{{ c }}</td>{% endfor %}</tr>{% endfor %}
</tbody></table></div>{% endfor %}</section>{% endfor %}
{% endblock %}"""

SUBMIT = """{% extends "base.html" %}{% block body %}
<h1>Submit</h1>
{% if message %}<p class="{{ 'problems' if failed else 'lead' }}">{{ message }}</p>{% endif %}
<form method="post" action="/submit" enctype="multipart/form-data" class="box">
<input type="hidden" name="csrf" value="{{ csrf }}">
<label for="phase">Phase</label><select id="phase" name="phase">{% for p in phases %}<option>{{ p }}</option>{% endfor %}</select>
<label for="file">Predictions (CSV, JSON Lines or the authors' JSON; at most {{ cap }})</label>
<input type="file" id="file" name="file">
<label for="method">Method</label><input type="text" id="method" name="method" maxlength="200">
<label for="notes">Notes</label><textarea id="notes" name="notes" rows="3" maxlength="2000"></textarea>
<br><button type="submit">Submit</button></form>
{% endblock %}"""

RULES = """{% extends "base.html" %}{% block body %}
<h1>Rules</h1>
{% for p in phase_rows %}<div class="box"><h3>{{ p.name }}</h3><dl class="facts">
<dt>open</dt><dd>{{ p.window }}</dd><dt>quota</dt><dd>{{ p.quota_per_day }} a UTC day, {{ p.quota_total }} in all</dd>
<dt>which submission counts</dt><dd>{{ p.rule }}</dd><dt>labels</dt><dd>{{ "hidden: results show only aggregates" if p.labels_hidden else "visible: the teams have them, and each result offers its per-pair table (ul14 score --pairs)" }}</dd>
<dt>split fingerprint</dt><dd><code>{{ p.fingerprint }}</code></dd>
<dt>invalid files</dt><dd>{{ invalid }}</dd></dl></div>{% endfor %}
<p>Every result is what <code>ul14 score</code> prints for the same file on the phase's split, or, for a
part, on a split of only that part's queries (and the file's rows of them). Until a phase is revealed a
team sees only its public part's results.</p>
{% endblock %}"""


def link(text) -> Markup:
    """A link for a plain http(s) URL (the whole text), anything else as escaped text."""
    if not text:
        return Markup("")
    url = safe_url(text)
    if url is None:
        return escape(text)
    return Markup('<a href="{}" rel="noopener noreferrer nofollow">{}</a>').format(url, text)


def environment() -> Environment:
    env = Environment(loader=DictLoader({"base.html": BASE, "board.html": BOARD, "login.html": LOGIN,
                                         "team.html": TEAM, "submit.html": SUBMIT, "rules.html": RULES}),
                      autoescape=True, undefined=StrictUndefined)
    env.globals["style"] = _STYLE  # our own constant, put in unescaped (|safe)
    env.filters["link"] = link
    return env
