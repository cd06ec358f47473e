"""Where the app finds its bundle, database and admin password: argv, then environment variables.

``streamlit run survey_app/app.py -- --bundle B --db URL`` passes them as arguments; tests (Streamlit's
AppTest cannot pass argv) and hosted deployments set ``SURVEY_BUNDLE`` and ``SURVEY_DB`` instead.
The admin password comes from Streamlit secrets (``survey_admin_password``) or ``SURVEY_ADMIN_PASSWORD``;
there is no default, and with none configured (or a blank one) the admin page does not exist.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass

from pipeline.common.errors import InputError

ENV_BUNDLE = "SURVEY_BUNDLE"
ENV_DB = "SURVEY_DB"
ENV_ADMIN_PASSWORD = "SURVEY_ADMIN_PASSWORD"
SECRET_ADMIN_PASSWORD = "survey_admin_password"


@dataclass(frozen=True)
class AppSettings:
    """The app's inputs."""

    bundle: str  # bundle folder made by `sculpt survey build`
    db: str  # SQLAlchemy URL of the survey database (or a path to a SQLite file)


def load_settings(argv: list[str] | None = None) -> AppSettings:
    """Settings from ``--bundle``/``--db`` in argv (default ``sys.argv[1:]``), else the environment."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--bundle")
    parser.add_argument("--db")
    args, _ = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    bundle = args.bundle or os.environ.get(ENV_BUNDLE)
    db = args.db or os.environ.get(ENV_DB)
    if not bundle:
        raise InputError(f"no survey bundle: pass --bundle or set {ENV_BUNDLE}", field="bundle")
    if not db:
        raise InputError(f"no survey database: pass --db or set {ENV_DB}", field="db")
    return AppSettings(bundle=bundle, db=db)


def _configured_passwords() -> list[tuple[str, object]]:
    """(source, value) of each admin password that is set: Streamlit secrets first, then the environment."""
    out: list[tuple[str, object]] = []
    try:
        import streamlit as st

        value = st.secrets.get(SECRET_ADMIN_PASSWORD)
    except Exception:  # no secrets.toml, or streamlit not running: only the environment counts
        value = None
    if value is not None:
        out.append((f"secrets {SECRET_ADMIN_PASSWORD}", value))
    if os.environ.get(ENV_ADMIN_PASSWORD) is not None:
        out.append((ENV_ADMIN_PASSWORD, os.environ[ENV_ADMIN_PASSWORD]))
    return out


def admin_password() -> str | None:
    """The configured admin password, or None when there is none (then the admin page is absent).

    A blank value (empty or whitespace only) counts as not set: it never opens the admin page.
    """
    for _source, value in _configured_passwords():
        if str(value).strip():
            return str(value)
    return None


def blank_admin_password() -> str | None:
    """Where an admin password is set but blank (``SURVEY_ADMIN_PASSWORD`` or the secret), else None.

    `sculpt survey serve` refuses to start then, rather than silently running without an admin page.
    """
    for source, value in _configured_passwords():
        if not str(value).strip():
            return source
    return None
