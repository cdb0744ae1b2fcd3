"""``ul14 serve``: a scoring server with hidden labels (issue 19).

What exists: the database (SQLAlchemy 2, Alembic migrations; SQLite by default, PostgreSQL by
URL), content-addressed submission files, teams with hashed tokens, phases with quotas, the job
queue with leases, workers that score with the same code as ``ul14 score``, and the web server
(:mod:`~ul14tools.serve.web`: pages and the JSON API of ``ul14 submit``) on the
:class:`~ul14tools.serve.store.Store` API, the seeded public/private partition of the test
queries (:mod:`~ul14tools.serve.partition`), ``reveal``, and ``export`` / ``init --from``
(:mod:`~ul14tools.serve.export`: a site as one self-contained JSON file).

Needs the ``serve`` extra (``pip install 'ul14tools[serve]'``); nothing outside this package
imports it, so the core install stays light.
"""
