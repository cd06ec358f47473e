"""Survey storage on SQLAlchemy 2 Core: items, raters, their item orders, answers and withdrawals.

Every answer is written in its own transaction and committed before the call returns, so a crash
loses at most the answer in flight. The schema enforces what the survey promises:
``CHECK (rating BETWEEN 1 AND 5)``, ``CHECK (question IN ('prompt', 'quality'))``,
``UNIQUE (rater_id, item_id, question)``, and foreign keys from answers to the rater's assignment
and to items, so an unknown item or an item not assigned to that rater is refused by the database
as well as by this API (which says why, as an InputError).

A new rater's items are chosen in one write transaction that first locks the ``bundle_seed`` row of
``survey_meta`` (``SELECT ... FOR UPDATE``; on SQLite the ``BEGIN IMMEDIATE`` write lock does it), so
concurrent arrivals are assigned one after another (``survey_app.assignment``). A database made by an
older version of this module is upgraded on open: missing tables are created and missing nullable
columns added (``ALTER TABLE ... ADD COLUMN``).

Backends (``storage_backends``): ``sqlite`` (a file, WAL journal, busy timeout, ``BEGIN IMMEDIATE``
for writes, foreign keys on, first-time setup under a ``<db>.lock`` file lock) and ``sqlalchemy``
(any SQLAlchemy URL, e.g. PostgreSQL). ``open_store(url)`` picks one from the URL.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import numbers
import os
import re
import secrets
import sqlite3
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator, Mapping, Sequence

from sqlalchemy import (CheckConstraint, Column, ForeignKey, ForeignKeyConstraint, Integer, MetaData,
                        PrimaryKeyConstraint, String, Table, Text, UniqueConstraint, create_engine, delete, event,
                        func, insert, inspect, or_, select, update)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, IntegrityError, OperationalError, ProgrammingError

from pipeline.common.errors import InputError
from pipeline.common.registry import Registry
from pipeline.trial.ratings import EXPORT_COLUMNS, QUESTIONS, RATING_MAX, RATING_MIN

from .assignment import DesignConfig, assignment_status, balanced_order, cutoff_iso, is_live, live_counts
from .bundle import Item

RATER_ID_RE = re.compile(r"[A-Za-z0-9_-]{4,64}")  # a rater id given without a platform
ANY_RATER_ID_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")  # what any stored rater id looks like
PLATFORMS = ("none", "prolific", "mturk")
PLATFORM_ID_RE = {"prolific": re.compile(r"[A-Za-z0-9]{1,64}"),  # PROLIFIC_PID (24 hex characters in practice)
                  "mturk": re.compile(r"[A-Z0-9]{8,64}")}  # MTurk workerId
EXTRA_ID_RE = re.compile(r"[A-Za-z0-9_-]{1,128}")  # study and session ids
MAX_VISIT_LEN = 128
MAX_REASON_LEN = 500

# The ratings table of DESIGN.md (pipeline.trial.ratings) and what a survey export adds to it.
SURVEY_EXPORT_COLUMNS = EXPORT_COLUMNS + ("platform", "study_id", "session_id", "visit_shown_at",
                                          "time_on_item_s", "active_time_s")
RATING_COLUMNS = SURVEY_EXPORT_COLUMNS
DESIGN_COLUMNS = ("rater_id", "item_id", "position", "kind", "shape", "source", "assigned_at", "shown_at",
                  "status")
WITHDRAWAL_COLUMNS = ("rater_id", "withdrawn_at", "answers_removed", "reason", "by")

metadata = MetaData()

survey_meta = Table(
    "survey_meta", metadata,
    Column("key", String(64), primary_key=True),
    Column("value", Text, nullable=False),
)

items_t = Table(
    "items", metadata,
    Column("item_id", String(64), primary_key=True),
    Column("kind", String(16), nullable=False),
    Column("image", String(255), nullable=False),
    Column("shape", String(255), nullable=False),
    Column("prompt", Text, nullable=False),
    Column("source", String(64), nullable=False),
    Column("trial", Text, nullable=False),
    Column("expected", Integer, nullable=True),
    Column("instruction", Text, nullable=True),
    CheckConstraint("kind IN ('shape', 'attention')", name="ck_items_kind"),
    CheckConstraint("expected IS NULL OR expected BETWEEN 1 AND 5", name="ck_items_expected"),
)

raters_t = Table(
    "raters", metadata,
    Column("rater_id", String(64), primary_key=True),
    Column("created_at", String(32), nullable=False),
    Column("finished_at", String(32), nullable=True),
    Column("platform", String(16), nullable=True),  # 'none', 'prolific', 'mturk' (NULL: made before platforms)
    Column("study_id", String(128), nullable=True),
    Column("session_id", String(128), nullable=True),
    Column("withdrawn_at", String(32), nullable=True),
)

assignments_t = Table(
    "assignments", metadata,
    Column("rater_id", String(64), ForeignKey("raters.rater_id"), nullable=False),
    Column("item_id", String(64), ForeignKey("items.item_id"), nullable=False),
    Column("position", Integer, nullable=False),  # 1-based place in this rater's order
    Column("assigned_at", String(32), nullable=False),
    Column("shown_at", String(32), nullable=True),  # the first showing
    Column("visit_shown_at", String(32), nullable=True),  # the first showing in the latest visit
    Column("visit_id", String(MAX_VISIT_LEN), nullable=True),  # that visit (the app's browser session)
    PrimaryKeyConstraint("rater_id", "position", name="pk_assignments"),
    UniqueConstraint("rater_id", "item_id", name="uq_assignments_rater_item"),
    CheckConstraint("position >= 1", name="ck_assignments_position"),
)

answers_t = Table(
    "answers", metadata,
    Column("answer_id", Integer, primary_key=True, autoincrement=True),
    Column("rater_id", String(64), ForeignKey("raters.rater_id"), nullable=False),
    Column("item_id", String(64), ForeignKey("items.item_id"), nullable=False),
    Column("question", String(16), nullable=False),
    Column("rating", Integer, nullable=False),
    Column("shown_at", String(32), nullable=True),
    Column("answered_at", String(32), nullable=False),
    Column("visit_shown_at", String(32), nullable=True),
    ForeignKeyConstraint(["rater_id", "item_id"], ["assignments.rater_id", "assignments.item_id"],
                         name="fk_answers_assignment"),
    CheckConstraint("rating BETWEEN 1 AND 5", name="ck_answers_rating"),
    CheckConstraint("question IN ('prompt', 'quality')", name="ck_answers_question"),
    UniqueConstraint("rater_id", "item_id", "question", name="uq_answers_rater_item_question"),
)

withdrawals_t = Table(
    "withdrawals", metadata,
    Column("rater_id", String(64), ForeignKey("raters.rater_id"), primary_key=True),
    Column("withdrawn_at", String(32), nullable=False),
    Column("answers_removed", Integer, nullable=False),
    Column("reason", Text, nullable=False),
    Column("by", String(64), nullable=False),
)


def now_iso() -> str:
    """The current UTC time as ISO 8601 with milliseconds (how every timestamp is stored)."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def seconds_between(start: str | None, end: str | None) -> float | None:
    """Seconds from ISO time ``start`` to ``end``; None when either is missing."""
    if not start or not end:
        return None
    return (datetime.fromisoformat(end) - datetime.fromisoformat(start)).total_seconds()


def redact_url(url: str) -> str:
    """``url`` with any password masked, for messages and export metadata."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


def _stored_rater_id(rater_id: object) -> bool:
    """Whether ``rater_id`` looks like any stored rater id (a cheap refusal before a query)."""
    return isinstance(rater_id, str) and ANY_RATER_ID_RE.fullmatch(rater_id) is not None


def check_rater_id(rater_id: str) -> str:
    """``rater_id`` if it is 4..64 characters of letters, digits, '-' or '_'; otherwise an InputError."""
    if not isinstance(rater_id, str) or not RATER_ID_RE.fullmatch(rater_id):
        raise InputError("a rater id is 4 to 64 letters, digits, '-' or '_'", field="rater_id", value=rater_id)
    return rater_id


def check_platform(platform: str) -> str:
    """``platform`` if it is one of PLATFORMS; otherwise an InputError."""
    if platform not in PLATFORMS:
        raise InputError(f"platform must be one of {', '.join(PLATFORMS)}", field="platform", value=platform)
    return platform


def check_platform_id(platform: str, platform_id: str) -> str:
    """A platform's participant id (PROLIFIC_PID: 1..64 letters or digits; MTurk workerId: 8..64
    upper-case letters or digits; no platform: a rater id) or an InputError."""
    check_platform(platform)
    if platform == "none":
        return check_rater_id(platform_id)
    rx = PLATFORM_ID_RE[platform]
    if not isinstance(platform_id, str) or not rx.fullmatch(platform_id):
        what = "1 to 64 letters or digits" if platform == "prolific" else "8 to 64 upper-case letters or digits"
        raise InputError(f"a {platform} participant id is {what}", field="rater_id", value=platform_id)
    return platform_id


def check_extra_id(name: str, value: str | None) -> str | None:
    """A study or session id: None, or 1..128 letters, digits, '-' or '_'; otherwise an InputError."""
    if value is None:
        return None
    if not isinstance(value, str) or not EXTRA_ID_RE.fullmatch(value):
        raise InputError("must be 1 to 128 letters, digits, '-' or '_'", field=name, value=value)
    return value


def check_rating(question: str, rating: object) -> int:
    """The rating as int if ``question`` is known and ``rating`` an integer in 1..5; else an InputError."""
    if question not in QUESTIONS:
        raise InputError(f"question must be one of {', '.join(QUESTIONS)}", field="question", value=question)
    if isinstance(rating, bool) or not isinstance(rating, numbers.Integral):
        raise InputError(f"rating must be an integer {RATING_MIN}..{RATING_MAX}", field=question, value=rating)
    if not RATING_MIN <= int(rating) <= RATING_MAX:
        raise InputError(f"rating {int(rating)} is outside {RATING_MIN}..{RATING_MAX}", field=question)
    return int(rating)


def _check_text(name: str, value: str, limit: int) -> str:
    if not isinstance(value, str) or not value.strip() or len(value) > limit:
        raise InputError(f"must be 1 to {limit} characters", field=name, value=value)
    return " ".join(value.split())


def _item_row(it: Item) -> dict:
    return dict(item_id=it.id, kind=it.kind, image=it.image, shape=it.shape, prompt=it.prompt or "",
                source=it.source, trial=it.trial or "", expected=it.expected, instruction=it.instruction)


def _row_item(r) -> Item:
    return Item(id=r.item_id, image=r.image, shape=r.shape, prompt=r.prompt, source=r.source, trial=r.trial,
                kind=r.kind, expected=r.expected, instruction=r.instruction)


def _write_csv_atomic(df, path: str | os.PathLike) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        df.to_csv(tmp, index=False)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def add_missing_columns(conn) -> list[str]:
    """Add to existing tables the nullable columns of ``metadata`` they lack (a database made by an
    older version); returns 'table.column' for each one added. A missing column that cannot be NULL
    is an InputError: such a database needs a new file."""
    insp = inspect(conn)
    prep = conn.dialect.identifier_preparer
    added = []
    for table in metadata.sorted_tables:
        if not insp.has_table(table.name):
            continue
        have = {c["name"] for c in insp.get_columns(table.name)}
        for col in table.columns:
            if col.name in have:
                continue
            if not col.nullable or col.primary_key:
                raise InputError(f"the table '{table.name}' lacks column '{col.name}', which this version "
                                 f"cannot add; export the ratings and use a new database", field="db")
            conn.exec_driver_sql(f"ALTER TABLE {prep.format_table(table)} ADD COLUMN "
                                 f"{prep.format_column(col)} {col.type.compile(dialect=conn.dialect)}")
            added.append(f"{table.name}.{col.name}")
    return added


def design_lock_statement():
    """``SELECT value FROM survey_meta WHERE key = 'bundle_seed' FOR UPDATE``: the row every assignment
    locks first, so concurrent arrivals are assigned one after another (SQLite renders no FOR UPDATE;
    its ``BEGIN IMMEDIATE`` write lock serialises them instead)."""
    return select(survey_meta.c.value).where(survey_meta.c.key == "bundle_seed").with_for_update()


class SurveyStore:
    """The survey's storage API over one SQLAlchemy engine; the app and the CLI only call this."""

    def __init__(self, url: str, *, engine: Engine | None = None):
        self.url = url
        self.engine = engine if engine is not None else self._make_engine(url)
        self._writer = self.engine  # engine whose transactions take the write lock up front

    def _make_engine(self, url: str) -> Engine:
        try:
            return create_engine(url, pool_pre_ping=True)
        except ArgumentError as e:
            raise InputError(f"not a database URL: {e}", field="db", value=redact_url(url)) from None
        except ModuleNotFoundError as e:
            raise InputError(f"the database driver '{e.name}' is not installed", field="db",
                             value=redact_url(url)) from None

    # --- schema and items ---------------------------------------------------------------------
    @contextlib.contextmanager
    def _setup_lock(self) -> Iterator[None]:
        """Held around first-time setup (schema creation and upgrade); the base class needs none."""
        yield

    def _schema_complete(self) -> bool:
        """Whether every table and column of ``metadata`` exists already (a read: nothing to write)."""
        with self.engine.connect() as conn:
            insp = inspect(conn)
            tables = set(insp.get_table_names())
            for table in metadata.sorted_tables:
                if table.name not in tables:
                    return False
                if not {c.name for c in table.columns} <= {c["name"] for c in insp.get_columns(table.name)}:
                    return False
        return True

    def create_schema(self) -> None:
        """Create the tables (and constraints) that do not exist yet and add the nullable columns an
        older database lacks; existing data is kept. Safe when several processes do it at once, and
        a read only when the schema is complete already."""
        try:
            if self._schema_complete():
                return
        except OperationalError as e:
            raise InputError(f"cannot open the database: {e.orig}", field="db", value=redact_url(self.url)) from None
        for attempt in range(5):
            try:
                with self._setup_lock(), self._writer.begin() as conn:
                    metadata.create_all(conn)
                    add_missing_columns(conn)
                return
            except (IntegrityError, ProgrammingError):  # another process created the same table meanwhile
                if attempt == 4:
                    raise
                time.sleep(0.05 * (attempt + 1))
            except OperationalError as e:
                raise InputError(f"cannot open the database: {e.orig}", field="db",
                                 value=redact_url(self.url)) from None

    def load_items(self, items: Sequence[Item], *, bundle_seed: int, bundle_config: Mapping | None = None) -> int:
        """Load a bundle's items once; returns how many were added (0 when already loaded).

        ``bundle_config`` (the bundle's build config) is kept in ``survey_meta`` beside the items,
        with its design (``items_per_rater``, ``assignment_timeout_s``) under keys of their own.

        A database that already holds another bundle's items, or the same items with another
        seed or another design, is refused, so answers are never attached to the wrong images.
        """
        ids = sorted(it.id for it in items)
        if len(set(ids)) != len(ids):
            raise InputError("bundle item ids are not unique")
        config = dict(bundle_config or {})
        design = DesignConfig.from_mapping(config)
        digest = hashlib.sha256("\n".join(ids).encode()).hexdigest()
        for attempt in range(2):
            try:
                with self._writer.begin() as conn:
                    meta = dict(conn.execute(select(survey_meta.c.key, survey_meta.c.value)).all())
                    existing = conn.execute(select(func.count()).select_from(items_t)).scalar_one()
                    if existing:
                        if meta.get("bundle_digest") != digest or meta.get("bundle_seed") != str(int(bundle_seed)):
                            raise InputError("the database already holds another bundle's items (or another "
                                             "seed); use a new database for this bundle", field="db",
                                             value=redact_url(self.url))
                        stored = self._design(meta)
                        if stored != design:  # the design is fixed once raters may have been assigned
                            raise InputError(f"the database was set up with items_per_rater="
                                             f"{stored.items_per_rater}, assignment_timeout_s="
                                             f"{stored.assignment_timeout_s:g}; this bundle says "
                                             f"{design.items_per_rater}, {design.assignment_timeout_s:g}. "
                                             "Use the bundle it was set up with, or a new database",
                                             field="db", value=redact_url(self.url))
                        return 0
                    conn.execute(insert(items_t), [_item_row(it) for it in items])
                    conn.execute(insert(survey_meta), [
                        {"key": "bundle_digest", "value": digest},
                        {"key": "bundle_seed", "value": str(int(bundle_seed))},
                        {"key": "created_at", "value": now_iso()},
                        {"key": "bundle_config", "value": json.dumps(config, sort_keys=True)},
                        {"key": "items_per_rater", "value": json.dumps(design.items_per_rater)},
                        {"key": "assignment_timeout_s", "value": json.dumps(design.assignment_timeout_s)},
                    ])
                return len(ids)
            except IntegrityError:  # a server beside this one loaded them at the same moment
                if attempt == 1:
                    raise
        return 0

    def meta(self) -> dict[str, str]:
        """What the database records about its survey: bundle digest, seed, config, design, creation time."""
        with self.engine.connect() as conn:
            return dict(conn.execute(select(survey_meta.c.key, survey_meta.c.value)).all())

    @staticmethod
    def _design(meta: Mapping[str, str]) -> DesignConfig:
        try:
            config = json.loads(meta.get("bundle_config") or "{}")
            for key in ("items_per_rater", "assignment_timeout_s"):
                if key in meta:
                    config[key] = json.loads(meta[key])
        except (ValueError, TypeError):
            raise InputError("the survey_meta table holds an unreadable bundle config", field="db") from None
        return DesignConfig.from_mapping(config if isinstance(config, dict) else {}, source="survey_meta")

    def design_config(self) -> dict:
        """The design of this survey: ``items_per_rater`` (None: every item) and ``assignment_timeout_s``."""
        d = self._design(self.meta())
        return {"items_per_rater": d.items_per_rater, "assignment_timeout_s": d.assignment_timeout_s}

    def items(self) -> list[Item]:
        """All items, sorted by id."""
        with self.engine.connect() as conn:
            return [_row_item(r) for r in conn.execute(select(items_t).order_by(items_t.c.item_id))]

    def get_item(self, item_id: str) -> Item:
        """One item; an unknown id is an InputError."""
        with self.engine.connect() as conn:
            r = conn.execute(select(items_t).where(items_t.c.item_id == item_id)).first()
        if r is None:
            raise InputError("unknown item", field="item_id", value=item_id)
        return _row_item(r)

    def bundle_seed(self) -> int:
        """The seed of the bundle the database holds; none loaded yet is an InputError."""
        with self.engine.connect() as conn:
            v = conn.execute(select(survey_meta.c.value).where(survey_meta.c.key == "bundle_seed")).scalar()
        if v is None:
            raise InputError("the database holds no bundle yet (serve a bundle first)", field="db",
                             value=redact_url(self.url))
        return int(v)

    # --- raters and assignment ----------------------------------------------------------------
    def _lock_design(self, conn) -> int:
        """Lock the survey's bundle_seed row for this transaction (serialises assignment) and return the seed."""
        v = conn.execute(design_lock_statement()).scalar()
        if v is None:
            raise InputError("the database holds no bundle yet (serve a bundle first)", field="db",
                             value=redact_url(self.url))
        return int(v)

    @staticmethod
    def _activity(conn) -> tuple[set[str], dict[str, str | None], set[tuple[str, str]]]:
        """(finished raters, rater -> last activity ISO time, fully answered (rater, item) pairs),
        over raters who have not withdrawn."""
        raters = conn.execute(select(raters_t.c.rater_id, raters_t.c.created_at, raters_t.c.finished_at)
                              .where(raters_t.c.withdrawn_at.is_(None))).all()
        shown = {r: (a, b) for r, a, b in conn.execute(
            select(assignments_t.c.rater_id, func.max(assignments_t.c.shown_at),
                   func.max(assignments_t.c.visit_shown_at)).group_by(assignments_t.c.rater_id)).all()}
        answered_last = dict(conn.execute(select(answers_t.c.rater_id, func.max(answers_t.c.answered_at))
                                          .group_by(answers_t.c.rater_id)).all())
        answered = {(r, i) for r, i, n in conn.execute(
            select(answers_t.c.rater_id, answers_t.c.item_id, func.count())
            .group_by(answers_t.c.rater_id, answers_t.c.item_id)).all() if n >= len(QUESTIONS)}
        last = {}
        for r in raters:
            times = [r.created_at, *shown.get(r.rater_id, (None, None)), answered_last.get(r.rater_id)]
            last[r.rater_id] = max(t for t in times if t)
        return {r.rater_id for r in raters if r.finished_at}, last, answered

    def _assign(self, conn, rater_id: str, seed: int, now: str) -> list[str]:
        """The item order for a new rater (balanced when the design says so), chosen under the lock."""
        design = self._design(dict(conn.execute(select(survey_meta.c.key, survey_meta.c.value)).all()))
        kinds = conn.execute(select(items_t.c.item_id, items_t.c.kind)).all()
        shape = sorted(i for i, k in kinds if k == "shape")
        attention = sorted(i for i, k in kinds if k == "attention")
        counts: Mapping[str, int] = {}
        if design.items_per_rater is not None and design.items_per_rater < len(shape):
            finished, last, answered = self._activity(conn)
            pairs = conn.execute(select(assignments_t.c.rater_id, assignments_t.c.item_id)).all()
            counts = live_counts(pairs, finished=finished, last_active=last, answered=answered,
                                 cutoff=cutoff_iso(now, design.assignment_timeout_s))
        return balanced_order(shape, attention, counts, design.items_per_rater, seed, rater_id)

    def _register(self, conn, rater_id: str, platform: str, study_id: str | None, session_id: str | None) -> None:
        seed = self._lock_design(conn)
        now = now_iso()
        order = self._assign(conn, rater_id, seed, now)
        conn.execute(insert(raters_t).values(rater_id=rater_id, created_at=now, platform=platform,
                                             study_id=study_id, session_id=session_id))
        conn.execute(insert(assignments_t), [
            dict(rater_id=rater_id, item_id=i, position=p, assigned_at=now) for p, i in enumerate(order, 1)])

    def new_rater(self, rater_id: str | None = None, *, platform: str = "none", study_id: str | None = None,
                  session_id: str | None = None) -> str:
        """Register a rater (a fresh unguessable token unless given) and record their item order:
        every item, or with ``items_per_rater`` in the bundle config a balanced subset (see
        ``survey_app.assignment``). A given id is checked against ``platform``'s id format; an id
        already registered is an InputError."""
        check_platform(platform)
        rater_id = check_platform_id(platform, rater_id) if rater_id is not None else secrets.token_urlsafe(12)
        study_id, session_id = check_extra_id("study_id", study_id), check_extra_id("session_id", session_id)
        try:
            with self._writer.begin() as conn:
                self._register(conn, rater_id, platform, study_id, session_id)
        except IntegrityError:
            raise InputError("rater is already registered", field="rater_id", value=rater_id) from None
        return rater_id

    def arrive(self, platform: str, platform_id: str, *, study_id: str | None = None,
               session_id: str | None = None) -> str:
        """A crowd participant's arrival: their platform id is their rater id. The first arrival
        registers them (two at once still make one rater), a later one returns the same id and fills
        in a study or session id not yet recorded. A rater who withdrew is refused (InputError)."""
        check_platform(platform)
        rater_id = check_platform_id(platform, platform_id)
        study_id, session_id = check_extra_id("study_id", study_id), check_extra_id("session_id", session_id)
        for attempt in range(3):
            try:
                with self._writer.begin() as conn:
                    self._lock_design(conn)
                    r = conn.execute(select(raters_t).where(raters_t.c.rater_id == rater_id)).first()
                    if r is None:
                        self._register(conn, rater_id, platform, study_id, session_id)
                        return rater_id
                    if r.withdrawn_at is not None:
                        raise InputError(f"this participant withdrew from the survey at {r.withdrawn_at[:19]}; "
                                         "their data was removed", field="rater_id", value=rater_id)
                    fill = {k: v for k, v in (("study_id", study_id), ("session_id", session_id))
                            if v is not None and getattr(r, k) is None}
                    if fill:
                        conn.execute(update(raters_t).where(raters_t.c.rater_id == rater_id).values(**fill))
                return rater_id
            except IntegrityError:  # registered by a request beside this one: the next try finds it
                if attempt == 2:
                    raise
        return rater_id

    def has_rater(self, rater_id: str) -> bool:
        """Whether ``rater_id`` is registered and has not withdrawn (a withdrawn rater's link stops working)."""
        if not _stored_rater_id(rater_id):
            return False
        with self.engine.connect() as conn:
            r = conn.execute(select(raters_t.c.withdrawn_at).where(raters_t.c.rater_id == rater_id)).first()
        return r is not None and r.withdrawn_at is None

    def rater_info(self, rater_id: str) -> dict | None:
        """What is recorded about one rater (rater_id, platform, study_id, session_id, created_at,
        finished_at, withdrawn_at, attention_passed), or None for an unknown id."""
        if not _stored_rater_id(rater_id):
            return None
        with self.engine.connect() as conn:
            r = conn.execute(select(raters_t).where(raters_t.c.rater_id == rater_id)).first()
            if r is None:
                return None
            attention = self._attention_results(conn, rater_id)
        return dict(rater_id=r.rater_id, platform=r.platform or "none", study_id=r.study_id,
                    session_id=r.session_id, created_at=r.created_at, finished_at=r.finished_at,
                    withdrawn_at=r.withdrawn_at, attention_passed=attention.get(r.rater_id))

    def is_withdrawn(self, rater_id: str) -> bool:
        """Whether this rater withdrew (False for an unknown id). Read on every page run: one column."""
        if not _stored_rater_id(rater_id):
            return False
        with self.engine.connect() as conn:
            r = conn.execute(select(raters_t.c.withdrawn_at).where(raters_t.c.rater_id == rater_id)).first()
        return r is not None and r.withdrawn_at is not None

    def order(self, rater_id: str) -> list[str]:
        """The item ids in the order recorded for this rater."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(assignments_t.c.item_id).where(assignments_t.c.rater_id == rater_id)
                                .order_by(assignments_t.c.position)).scalars().all()
        if not rows:
            raise InputError("unknown rater", field="rater_id", value=rater_id)
        return list(rows)

    def mark_shown(self, rater_id: str, item_id: str, *, visit: str | None = None) -> None:
        """Record that the rater sees the item: ``shown_at`` keeps the first showing ever, and
        ``visit_shown_at`` the first showing in this visit (``visit``: the app's browser session id;
        a showing in another visit overwrites it, so a break between visits is not time on the item).
        """
        if visit is not None and (not isinstance(visit, str) or not 0 < len(visit) <= MAX_VISIT_LEN):
            raise InputError(f"a visit id is 1 to {MAX_VISIT_LEN} characters", field="visit", value=visit)
        now = now_iso()
        a = assignments_t.c
        where = [a.rater_id == rater_id, a.item_id == item_id]
        if visit is None:
            stmt = update(assignments_t).where(*where, or_(a.shown_at.is_(None), a.visit_shown_at.is_(None))) \
                .values(shown_at=func.coalesce(a.shown_at, now), visit_shown_at=func.coalesce(a.visit_shown_at, now))
        else:
            stmt = update(assignments_t).where(*where, or_(a.visit_id.is_(None), a.visit_id != visit)) \
                .values(shown_at=func.coalesce(a.shown_at, now), visit_shown_at=now, visit_id=visit)
        with self._writer.begin() as conn:
            conn.execute(stmt)

    def finish(self, rater_id: str) -> None:
        """Mark the rater finished (kept from the first call)."""
        with self._writer.begin() as conn:
            conn.execute(update(raters_t).where(raters_t.c.rater_id == rater_id, raters_t.c.finished_at.is_(None))
                         .values(finished_at=now_iso()))

    # --- withdrawal ---------------------------------------------------------------------------
    def withdraw(self, rater_id: str, *, reason: str = "requested", by: str = "admin") -> int:
        """Remove a rater's answers and assignments (they stop counting for the design), keep the
        raters row with ``withdrawn_at`` set, and record it in ``withdrawals``; returns the number of
        answers removed. Nobody else's rows change. An unknown rater, or one who already withdrew,
        is an InputError."""
        reason, by = _check_text("reason", reason, MAX_REASON_LEN), _check_text("by", by, 64)
        if not _stored_rater_id(rater_id):
            raise InputError("unknown rater", field="rater_id", value=rater_id)
        for attempt in range(3):
            try:
                with self._writer.begin() as conn:
                    r = conn.execute(select(raters_t.c.withdrawn_at).where(raters_t.c.rater_id == rater_id)
                                     .with_for_update()).first()
                    if r is None:
                        raise InputError("unknown rater", field="rater_id", value=rater_id)
                    if r.withdrawn_at is not None:
                        raise InputError(f"rater already withdrew at {r.withdrawn_at[:19]}", field="rater_id",
                                         value=rater_id)
                    now = now_iso()
                    n = conn.execute(delete(answers_t).where(answers_t.c.rater_id == rater_id)).rowcount
                    conn.execute(delete(assignments_t).where(assignments_t.c.rater_id == rater_id))
                    conn.execute(update(raters_t).where(raters_t.c.rater_id == rater_id).values(withdrawn_at=now))
                    conn.execute(insert(withdrawals_t).values(rater_id=rater_id, withdrawn_at=now,
                                                              answers_removed=int(n), reason=reason, by=by))
                return int(n)
            except IntegrityError:  # an answer committed meanwhile (or a second withdrawal): try again
                if attempt == 2:
                    raise
        raise AssertionError("unreachable")

    def withdrawals(self) -> list[dict]:
        """Every withdrawal: rater_id, withdrawn_at, answers_removed, reason, by (oldest first)."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(withdrawals_t).order_by(withdrawals_t.c.withdrawn_at,
                                                               withdrawals_t.c.rater_id)).all()
        return [dict(rater_id=r.rater_id, withdrawn_at=r.withdrawn_at, answers_removed=int(r.answers_removed),
                     reason=r.reason, by=r.by) for r in rows]

    # --- answers ------------------------------------------------------------------------------
    def answer(self, rater_id: str, item_id: str, question: str, rating: int) -> None:
        """Store one answer in its own transaction, committed on return.

        Refused with an InputError: a question other than 'prompt'/'quality', a rating that is not
        an integer 1..5, an unknown rater or item, an item not assigned to this rater, an answer
        already given, a rater who withdrew.
        """
        self.answer_item(rater_id, item_id, {question: rating})

    def answer_item(self, rater_id: str, item_id: str, ratings: Mapping[str, int]) -> None:
        """Store a rater's answers to one item (the questions given) in one transaction."""
        if not ratings:
            raise InputError("no answers given", field="item_id", value=item_id)
        clean = {q: check_rating(q, r) for q, r in ratings.items()}
        now = now_iso()
        try:
            with self._writer.begin() as conn:
                # FOR SHARE on servers that have it: a withdrawal of this rater waits for this answer
                r = conn.execute(select(raters_t.c.withdrawn_at).where(raters_t.c.rater_id == rater_id)
                                 .with_for_update(read=True)).first()
                if r is not None and r.withdrawn_at is not None:
                    raise InputError("this rater withdrew; no answer is stored", field="rater_id", value=rater_id)
                a = conn.execute(select(assignments_t.c.shown_at, assignments_t.c.visit_shown_at).where(
                    assignments_t.c.rater_id == rater_id, assignments_t.c.item_id == item_id)).first()
                if a is None:
                    self._refuse_unassigned(conn, rater_id, item_id)
                # one multi-row INSERT (not executemany): psycopg's pipelined executemany logs an aborted
                # pipeline on every refused duplicate
                conn.execute(insert(answers_t).values([
                    dict(rater_id=rater_id, item_id=item_id, question=q, rating=v, shown_at=a.shown_at,
                         visit_shown_at=a.visit_shown_at, answered_at=now) for q, v in clean.items()]))
        except IntegrityError:
            raise InputError(f"item already answered ({', '.join(clean)}); an answer is never changed",
                             field="item_id", value=item_id) from None

    @staticmethod
    def _refuse_unassigned(conn, rater_id: str, item_id: str) -> None:
        if conn.execute(select(items_t.c.item_id).where(items_t.c.item_id == item_id)).first() is None:
            raise InputError("unknown item", field="item_id", value=item_id)
        if conn.execute(select(raters_t.c.rater_id).where(raters_t.c.rater_id == rater_id)).first() is None:
            raise InputError("unknown rater", field="rater_id", value=rater_id)
        raise InputError("item is not assigned to this rater", field="item_id", value=item_id)

    def answered_questions(self, rater_id: str, item_id: str) -> set[str]:
        """Which questions this rater has answered for this item (never the values)."""
        with self.engine.connect() as conn:
            return set(conn.execute(select(answers_t.c.question).where(
                answers_t.c.rater_id == rater_id, answers_t.c.item_id == item_id)).scalars())

    def _answered_counts(self, conn, rater_id: str) -> dict[str, int]:
        rows = conn.execute(select(answers_t.c.item_id, func.count()).where(answers_t.c.rater_id == rater_id)
                            .group_by(answers_t.c.item_id)).all()
        return {i: n for i, n in rows}

    def next_item(self, rater_id: str) -> tuple[int, Item] | None:
        """(position, item) of the first item in the rater's order not fully answered; None when done."""
        with self.engine.connect() as conn:
            counts = self._answered_counts(conn, rater_id)
            rows = conn.execute(select(assignments_t.c.position, assignments_t.c.item_id)
                                .where(assignments_t.c.rater_id == rater_id)
                                .order_by(assignments_t.c.position)).all()
            if not rows:
                raise InputError("unknown rater", field="rater_id", value=rater_id)
            for pos, item_id in rows:
                if counts.get(item_id, 0) < len(QUESTIONS):
                    r = conn.execute(select(items_t).where(items_t.c.item_id == item_id)).one()
                    return pos, _row_item(r)
        return None

    def progress(self, rater_id: str) -> tuple[int, int]:
        """(items fully answered, items assigned) for one rater."""
        with self.engine.connect() as conn:
            counts = self._answered_counts(conn, rater_id)
            total = conn.execute(select(func.count()).select_from(assignments_t)
                                 .where(assignments_t.c.rater_id == rater_id)).scalar_one()
        return sum(1 for n in counts.values() if n >= len(QUESTIONS)), int(total)

    # --- admin and export ---------------------------------------------------------------------
    def _attention_results(self, conn, rater_id: str | None = None) -> dict[str, bool]:
        """rater_id -> whether every attention-check answer they gave was the value asked for."""
        q = (select(answers_t.c.rater_id, answers_t.c.rating, items_t.c.expected)
             .join(items_t, items_t.c.item_id == answers_t.c.item_id).where(items_t.c.kind == "attention"))
        if rater_id is not None:
            q = q.where(answers_t.c.rater_id == rater_id)
        out: dict[str, bool] = {}
        for rater, rating, expected in conn.execute(q).all():
            out[rater] = out.get(rater, True) and rating == expected
        return out

    def rater_progress(self) -> list[dict]:
        """Per rater: rater_id, platform, started, finished, withdrawn, items answered, items assigned,
        last answer, attention passed (withdrawn raters are listed, with nothing answered or assigned)."""
        with self.engine.connect() as conn:
            raters = conn.execute(select(raters_t).order_by(raters_t.c.created_at, raters_t.c.rater_id)).all()
            assigned = dict(conn.execute(select(assignments_t.c.rater_id, func.count())
                                         .group_by(assignments_t.c.rater_id)).all())
            per_item = select(answers_t.c.rater_id, answers_t.c.item_id, func.count().label("n")) \
                .group_by(answers_t.c.rater_id, answers_t.c.item_id).subquery()
            done = dict(conn.execute(select(per_item.c.rater_id, func.count())
                                     .where(per_item.c.n >= len(QUESTIONS)).group_by(per_item.c.rater_id)).all())
            last = dict(conn.execute(select(answers_t.c.rater_id, func.max(answers_t.c.answered_at))
                                     .group_by(answers_t.c.rater_id)).all())
            attention = self._attention_results(conn)
        return [dict(rater_id=r.rater_id, platform=r.platform or "none", started_at=r.created_at,
                     finished_at=r.finished_at, withdrawn_at=r.withdrawn_at,
                     answered=int(done.get(r.rater_id, 0)), assigned=int(assigned.get(r.rater_id, 0)),
                     last_answer_at=last.get(r.rater_id), attention_passed=attention.get(r.rater_id))
                for r in raters]

    def item_progress(self) -> list[dict]:
        """Per item: item_id, kind, shape, source, how many raters answered it fully, assigned to."""
        with self.engine.connect() as conn:
            items = conn.execute(select(items_t).order_by(items_t.c.item_id)).all()
            per = select(answers_t.c.item_id, answers_t.c.rater_id, func.count().label("n")) \
                .group_by(answers_t.c.item_id, answers_t.c.rater_id).subquery()
            done = dict(conn.execute(select(per.c.item_id, func.count()).where(per.c.n >= len(QUESTIONS))
                                     .group_by(per.c.item_id)).all())
            assigned = dict(conn.execute(select(assignments_t.c.item_id, func.count())
                                         .group_by(assignments_t.c.item_id)).all())
        return [dict(item_id=r.item_id, kind=r.kind, shape=r.shape, source=r.source,
                     raters_done=int(done.get(r.item_id, 0)), raters_assigned=int(assigned.get(r.item_id, 0)))
                for r in items]

    def ratings_rows(self) -> list[dict]:
        """The ratings table of DESIGN.md, one dict per answer (columns RATING_COLUMNS); a rater who
        withdrew has no rows. ``time_on_item_s`` runs from the first showing (breaks included),
        ``active_time_s`` from the showing in the visit that answered."""
        q = (select(answers_t.c.rater_id, answers_t.c.item_id, answers_t.c.question, answers_t.c.rating,
                    items_t.c.shape, items_t.c.source, items_t.c.trial, assignments_t.c.position,
                    answers_t.c.shown_at, answers_t.c.answered_at, answers_t.c.visit_shown_at, items_t.c.kind,
                    items_t.c.expected, raters_t.c.platform, raters_t.c.study_id, raters_t.c.session_id)
             .join(items_t, items_t.c.item_id == answers_t.c.item_id)
             .join(assignments_t, (assignments_t.c.rater_id == answers_t.c.rater_id)
                   & (assignments_t.c.item_id == answers_t.c.item_id))
             .join(raters_t, raters_t.c.rater_id == answers_t.c.rater_id)
             .where(raters_t.c.withdrawn_at.is_(None))
             .order_by(answers_t.c.rater_id, assignments_t.c.position, answers_t.c.question))
        with self.engine.connect() as conn:
            rows = conn.execute(q).all()
            attention = self._attention_results(conn)
        out = []
        for r in rows:
            out.append(dict(rater_id=r.rater_id, item_id=r.item_id, question=r.question, rating=int(r.rating),
                            shape=r.shape, source=r.source, trial=r.trial, position=int(r.position),
                            shown_at=r.shown_at, answered_at=r.answered_at,
                            attention_check=r.kind == "attention", attention_expected=r.expected,
                            rater_attention_passed=attention.get(r.rater_id),
                            platform=r.platform or "none", study_id=r.study_id, session_id=r.session_id,
                            visit_shown_at=r.visit_shown_at,
                            time_on_item_s=seconds_between(r.shown_at, r.answered_at),
                            active_time_s=seconds_between(r.visit_shown_at, r.answered_at)))
        return out

    def ratings_frame(self, *, drop_attention: bool = False, drop_failed_raters: bool = False):
        """The ratings table as a pandas DataFrame (header present even with no answers)."""
        import pandas as pd

        df = pd.DataFrame(self.ratings_rows(), columns=list(RATING_COLUMNS))
        if drop_failed_raters:
            df = df[df["rater_attention_passed"].ne(False)]
        if drop_attention:
            df = df[~df["attention_check"].astype(bool)]
        df = df.astype({"rating": "int64", "position": "int64"}) if len(df) else df
        df["attention_expected"] = df["attention_expected"].astype("Int64")
        df = df.astype({"time_on_item_s": "float64", "active_time_s": "float64"})
        return df.reset_index(drop=True)

    def export_csv(self, path: str | os.PathLike, **kw) -> int:
        """Write the ratings table to ``path`` atomically; returns the number of rows."""
        df = self.ratings_frame(**kw)
        _write_csv_atomic(df, path)
        return len(df)

    def design_rows(self) -> list[dict]:
        """Every assignment (who was given what): rater_id, item_id, position, kind, shape, source,
        assigned_at, shown_at and status: 'answered' (every question), 'pending' (still counts) or
        'released' (an unfinished rater idle past the timeout). A withdrawn rater has none."""
        q = (select(assignments_t.c.rater_id, assignments_t.c.item_id, assignments_t.c.position,
                    assignments_t.c.assigned_at, assignments_t.c.shown_at, items_t.c.kind, items_t.c.shape,
                    items_t.c.source)
             .join(items_t, items_t.c.item_id == assignments_t.c.item_id)
             .order_by(assignments_t.c.rater_id, assignments_t.c.position))
        with self.engine.connect() as conn:
            design = self._design(dict(conn.execute(select(survey_meta.c.key, survey_meta.c.value)).all()))
            rows = conn.execute(q).all()
            finished, last, answered = self._activity(conn)
        cutoff = cutoff_iso(now_iso(), design.assignment_timeout_s)
        out = []
        for r in rows:
            done = (r.rater_id, r.item_id) in answered
            live = is_live(r.rater_id in finished, last.get(r.rater_id), done, cutoff)
            out.append(dict(rater_id=r.rater_id, item_id=r.item_id, position=int(r.position), kind=r.kind,
                            shape=r.shape, source=r.source, assigned_at=r.assigned_at, shown_at=r.shown_at,
                            status=assignment_status(done, live)))
        return out

    def design_frame(self):
        """The design table as a pandas DataFrame (columns DESIGN_COLUMNS)."""
        import pandas as pd

        df = pd.DataFrame(self.design_rows(), columns=list(DESIGN_COLUMNS))
        return df.astype({"position": "int64"}) if len(df) else df

    def export_design_csv(self, path: str | os.PathLike) -> int:
        """Write the design table to ``path`` atomically; returns the number of rows."""
        df = self.design_frame()
        _write_csv_atomic(df, path)
        return len(df)

    def dispose(self) -> None:
        """Close the engine's connections."""
        self.engine.dispose()


def _is_busy(e: BaseException) -> bool:
    text = str(e).lower()
    return "locked" in text or "busy" in text


class SqliteStore(SurveyStore):
    """A SQLite file: WAL journal, busy timeout, foreign keys on, writes take the lock at BEGIN.

    SQLite does not wait on its busy handler for every lock: a deferred transaction that has read
    and then writes after another connection committed fails at once with "database is locked",
    and so can the switch to WAL on a new file. So first-time setup (the WAL switch, schema
    creation and upgrade) runs under an exclusive ``fcntl`` lock on ``<db>.lock`` and in a
    ``BEGIN IMMEDIATE`` transaction, and the WAL switch retries with backoff while the file is busy.
    """

    def __init__(self, url: str, *, busy_timeout_s: float = 30.0):
        self.busy_timeout_s = float(busy_timeout_s)
        super().__init__(url)
        self._writer = self.engine.execution_options(sqlite_begin="IMMEDIATE")

    def _db_path(self) -> Path | None:
        db = make_url(self.url).database
        if not db or db == ":memory:" or db.startswith("file:"):
            return None
        return Path(db).expanduser()

    @contextlib.contextmanager
    def _setup_lock(self) -> Iterator[None]:
        """An exclusive lock on ``<db>.lock`` (waits up to the busy timeout), where fcntl exists."""
        path = self._db_path()
        try:
            import fcntl
        except ImportError:  # not POSIX: the IMMEDIATE transaction alone
            fcntl = None
        if path is None or fcntl is None:
            yield
            return
        lock_path = path.with_name(path.name + ".lock")
        try:
            f = open(lock_path, "a+")
        except OSError as e:
            raise InputError(f"cannot create the lock file beside the database: {e.strerror}",
                             field="db", value=str(lock_path)) from None
        with f:
            deadline = time.monotonic() + self.busy_timeout_s
            while True:
                try:
                    fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        raise InputError("another process has been setting up the database for too long",
                                         field="db", value=redact_url(self.url)) from None
                    time.sleep(0.02)
            try:
                yield
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    def _make_engine(self, url: str) -> Engine:
        u = make_url(url)
        if u.database and u.database != ":memory:" and not u.database.startswith("file:"):
            Path(u.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(u, connect_args={"timeout": self.busy_timeout_s})
        timeout_ms = int(self.busy_timeout_s * 1000)
        busy_timeout_s = self.busy_timeout_s

        @event.listens_for(engine, "connect")
        def _on_connect(dbapi_conn, _record):  # our own BEGIN below; pysqlite's is switched off
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute(f"PRAGMA busy_timeout = {timeout_ms}")
            _set_wal(cur, busy_timeout_s)
            cur.execute("PRAGMA synchronous = FULL")
            cur.execute("PRAGMA foreign_keys = ON")
            cur.close()

        @event.listens_for(engine, "begin")
        def _on_begin(conn):
            mode = conn.get_execution_options().get("sqlite_begin", "DEFERRED")
            conn.exec_driver_sql(f"BEGIN {mode}")

        return engine


def _set_wal(cur, timeout_s: float) -> None:
    """``PRAGMA journal_mode = WAL``, retried with backoff while another connection holds the lock
    it needs (SQLite answers that at once, or by leaving the mode unchanged, without waiting)."""
    deadline = time.monotonic() + timeout_s
    delay = 0.005
    while True:
        try:
            mode = str(cur.execute("PRAGMA journal_mode = WAL").fetchone()[0]).lower()
            if mode in ("wal", "memory"):
                return
            err: BaseException = sqlite3.OperationalError(f"cannot switch to the WAL journal (still {mode}): "
                                                          "database is locked")
        except sqlite3.OperationalError as e:
            if not _is_busy(e):
                raise
            err = e
        if time.monotonic() > deadline:
            raise err
        time.sleep(delay)
        delay = min(delay * 2, 0.25)


storage_backends: Registry[SurveyStore] = Registry("survey storage backend")


@storage_backends.register("sqlite")
def _make_sqlite(url: str, **kw) -> SurveyStore:
    return SqliteStore(url, **kw)


@storage_backends.register("sqlalchemy")
def _make_sqlalchemy(url: str, **kw) -> SurveyStore:
    return SurveyStore(url, **kw)


def normalise_url(url_or_path: str | os.PathLike) -> str:
    """A database URL: ``sqlite:///x.sqlite`` and ``postgresql://...`` as given, a bare path as SQLite."""
    text = str(url_or_path)
    if "://" in text or text.startswith("sqlite:"):
        return text
    return f"sqlite:///{Path(text).expanduser().resolve()}"


def open_store(url: str | os.PathLike, backend: str | None = None, *, create: bool = False, **kw) -> SurveyStore:
    """Open survey storage at ``url`` with ``backend`` (default: 'sqlite' for SQLite URLs, else 'sqlalchemy')."""
    url = normalise_url(url)
    if backend is None:
        backend = "sqlite" if url.startswith("sqlite") else "sqlalchemy"
    store = storage_backends.create(backend, url=url, **kw)
    if create:
        store.create_schema()
    return store


__all__ = ["SurveyStore", "SqliteStore", "storage_backends", "open_store", "normalise_url", "QUESTIONS",
           "RATING_COLUMNS", "SURVEY_EXPORT_COLUMNS", "DESIGN_COLUMNS", "WITHDRAWAL_COLUMNS", "PLATFORMS",
           "add_missing_columns", "check_rating", "check_rater_id", "check_platform", "check_platform_id",
           "check_extra_id", "now_iso", "redact_url", "seconds_between"]
