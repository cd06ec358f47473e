"""The Streamlit survey in which raters score shapes, and its storage.

- ``bundle``: ``build_bundle(trials, out, BuildConfig)`` / ``load_bundle(path)``: the items, under opaque ids,
  and the study's settings (platform and codes, items per rater).
- ``storage``: ``open_store(url)`` -> ``SurveyStore`` (SQLite with WAL by default, PostgreSQL or another
  SQLAlchemy URL): raters, assignments, answers, withdrawals, the design.
- ``assignment``: the balanced design (K items per rater, least-assigned first, idle raters' items released).
- ``ordering``: ``item_order(ids, bundle_seed, rater_id)``: each rater's seeded order, a shape item first.
- ``crowd``: Prolific / MTurk links, completion codes and URLs.
- ``app.py`` (Streamlit entry), ``rater_view``, ``admin_view``: thin pages over the storage API.
- ``cli``: ``sculpt survey build|serve|export|status|withdraw``.
"""
