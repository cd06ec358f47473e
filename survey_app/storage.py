"""Survey storage on SQLAlchemy 2 Core: items, raters, their item orders, and answers.

Every answer is written in its own transaction and committed before the call returns, so a crash
loses at most the answer in flight. The schema enforces what the survey promises:
``CHECK (rating BETWEEN 1 AND 5)``, ``CHECK (question IN ('prompt', 'quality'))``,
``UNIQUE (rater_id, item_id, question)``, and foreign keys from answers to the rater's assignment
and to items, so an unknown item or an item not assigned to that rater is refused by the database
as well as by this API (which says why, as an InputError).

Backends (``storage_backends``): ``sqlite`` (a file, WAL journal, busy timeout, ``BEGIN IMMEDIATE``
for writes, foreign keys on) and ``sqlalchemy`` (any SQLAlchemy URL, e.g. PostgreSQL).
``open_store(url)`` picks one from the URL.
"""

from __future__ import annotations

import hashlib
import json
import numbers
import os
import re
import secrets
import tempfile
from datetime import datetime, timezone
from pathlib import Path
from typing import Mapping, Sequence

from sqlalchemy import (CheckConstraint, Column, ForeignKey, ForeignKeyConstraint, Integer, MetaData,
                        PrimaryKeyConstraint, String, Table, Text, UniqueConstraint, create_engine, event, func,
                        insert, select, update)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, IntegrityError, OperationalError

from pipeline.common.errors import InputError
from pipeline.common.registry import Registry
from pipeline.trial.ratings import EXPORT_COLUMNS, QUESTIONS, RATING_MAX, RATING_MIN

from .bundle import Item
from .ordering import item_order

RATER_ID_RE = re.compile(r"[A-Za-z0-9_-]{4,64}")

# The ratings table of DESIGN.md (pipeline.trial.ratings): the required columns, then what exports add.
RATING_COLUMNS = EXPORT_COLUMNS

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
)

assignments_t = Table(
    "assignments", metadata,
    Column("rater_id", String(64), ForeignKey("raters.rater_id"), nullable=False),
    Column("item_id", String(64), ForeignKey("items.item_id"), nullable=False),
    Column("position", Integer, nullable=False),  # 1-based place in this rater's order
    Column("assigned_at", String(32), nullable=False),
    Column("shown_at", String(32), nullable=True),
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
    ForeignKeyConstraint(["rater_id", "item_id"], ["assignments.rater_id", "assignments.item_id"],
                         name="fk_answers_assignment"),
    CheckConstraint("rating BETWEEN 1 AND 5", name="ck_answers_rating"),
    CheckConstraint("question IN ('prompt', 'quality')", name="ck_answers_question"),
    UniqueConstraint("rater_id", "item_id", "question", name="uq_answers_rater_item_question"),
)


def now_iso() -> str:
    """The current UTC time as ISO 8601 with milliseconds (how every timestamp is stored)."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def redact_url(url: str) -> str:
    """``url`` with any password masked, for messages and export metadata."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


def check_rater_id(rater_id: str) -> str:
    """``rater_id`` if it is 4..64 characters of letters, digits, '-' or '_'; otherwise an InputError."""
    if not isinstance(rater_id, str) or not RATER_ID_RE.fullmatch(rater_id):
        raise InputError("a rater id is 4 to 64 letters, digits, '-' or '_'", field="rater_id", value=rater_id)
    return rater_id


def check_rating(question: str, rating: object) -> int:
    """The rating as int if ``question`` is known and ``rating`` an integer in 1..5; else an InputError."""
    if question not in QUESTIONS:
        raise InputError(f"question must be one of {', '.join(QUESTIONS)}", field="question", value=question)
    if isinstance(rating, bool) or not isinstance(rating, numbers.Integral):
        raise InputError(f"rating must be an integer {RATING_MIN}..{RATING_MAX}", field=question, value=rating)
    if not RATING_MIN <= int(rating) <= RATING_MAX:
        raise InputError(f"rating {int(rating)} is outside {RATING_MIN}..{RATING_MAX}", field=question)
    return int(rating)


def _item_row(it: Item) -> dict:
    return dict(item_id=it.id, kind=it.kind, image=it.image, shape=it.shape, prompt=it.prompt or "",
                source=it.source, trial=it.trial or "", expected=it.expected, instruction=it.instruction)


def _row_item(r) -> Item:
    return Item(id=r.item_id, image=r.image, shape=r.shape, prompt=r.prompt, source=r.source, trial=r.trial,
                kind=r.kind, expected=r.expected, instruction=r.instruction)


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
    def create_schema(self) -> None:
        """Create the tables (and constraints) that do not exist yet; existing data is kept."""
        try:
            metadata.create_all(self.engine)
        except OperationalError as e:
            raise InputError(f"cannot open the database: {e.orig}", field="db", value=redact_url(self.url)) from None

    def load_items(self, items: Sequence[Item], *, bundle_seed: int, bundle_config: Mapping | None = None) -> int:
        """Load a bundle's items once; returns how many were added (0 when already loaded).

        ``bundle_config`` (the bundle's build config) is kept in ``survey_meta`` beside the items.

        A database that already holds another bundle's items, or the same items with another
        seed, is refused, so answers are never attached to the wrong images.
        """
        ids = sorted(it.id for it in items)
        if len(set(ids)) != len(ids):
            raise InputError("bundle item ids are not unique")
        digest = hashlib.sha256("\n".join(ids).encode()).hexdigest()
        with self._writer.begin() as conn:
            meta = dict(conn.execute(select(survey_meta.c.key, survey_meta.c.value)).all())
            existing = conn.execute(select(func.count()).select_from(items_t)).scalar_one()
            if existing:
                if meta.get("bundle_digest") != digest or meta.get("bundle_seed") != str(int(bundle_seed)):
                    raise InputError("the database already holds another bundle's items (or another seed); "
                                     "use a new database for this bundle", field="db", value=redact_url(self.url))
                return 0
            conn.execute(insert(items_t), [_item_row(it) for it in items])
            conn.execute(insert(survey_meta), [
                {"key": "bundle_digest", "value": digest},
                {"key": "bundle_seed", "value": str(int(bundle_seed))},
                {"key": "created_at", "value": now_iso()},
                {"key": "bundle_config", "value": json.dumps(dict(bundle_config or {}), sort_keys=True)},
            ])
        return len(ids)

    def meta(self) -> dict[str, str]:
        """What the database records about its survey: bundle digest, seed, config, creation time."""
        with self.engine.connect() as conn:
            return dict(conn.execute(select(survey_meta.c.key, survey_meta.c.value)).all())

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
        with self.engine.connect() as conn:
            v = conn.execute(select(survey_meta.c.value).where(survey_meta.c.key == "bundle_seed")).scalar()
        if v is None:
            raise InputError("the database holds no bundle yet (serve a bundle first)", field="db",
                             value=redact_url(self.url))
        return int(v)

    # --- raters -------------------------------------------------------------------------------
    def new_rater(self, rater_id: str | None = None) -> str:
        """Register a rater (a fresh unguessable token unless given) and record their item order."""
        rater_id = check_rater_id(rater_id) if rater_id is not None else secrets.token_urlsafe(12)
        seed = self.bundle_seed()
        ids = [it.id for it in self.items()]
        order = item_order(ids, seed, rater_id)
        now = now_iso()
        try:
            with self._writer.begin() as conn:
                conn.execute(insert(raters_t).values(rater_id=rater_id, created_at=now))
                conn.execute(insert(assignments_t), [
                    dict(rater_id=rater_id, item_id=i, position=p, assigned_at=now) for p, i in enumerate(order, 1)])
        except IntegrityError:
            raise InputError("rater is already registered", field="rater_id", value=rater_id) from None
        return rater_id

    def has_rater(self, rater_id: str) -> bool:
        if not isinstance(rater_id, str) or not RATER_ID_RE.fullmatch(rater_id):
            return False
        with self.engine.connect() as conn:
            return conn.execute(select(raters_t.c.rater_id).where(raters_t.c.rater_id == rater_id)).first() is not None

    def order(self, rater_id: str) -> list[str]:
        """The item ids in the order recorded for this rater."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(assignments_t.c.item_id).where(assignments_t.c.rater_id == rater_id)
                                .order_by(assignments_t.c.position)).scalars().all()
        if not rows:
            raise InputError("unknown rater", field="rater_id", value=rater_id)
        return list(rows)

    def mark_shown(self, rater_id: str, item_id: str) -> None:
        """Record when the rater first saw the item (later calls keep the first time)."""
        with self._writer.begin() as conn:
            conn.execute(update(assignments_t)
                         .where(assignments_t.c.rater_id == rater_id, assignments_t.c.item_id == item_id,
                                assignments_t.c.shown_at.is_(None))
                         .values(shown_at=now_iso()))

    def finish(self, rater_id: str) -> None:
        """Mark the rater finished (kept from the first call)."""
        with self._writer.begin() as conn:
            conn.execute(update(raters_t).where(raters_t.c.rater_id == rater_id, raters_t.c.finished_at.is_(None))
                         .values(finished_at=now_iso()))

    # --- answers ------------------------------------------------------------------------------
    def answer(self, rater_id: str, item_id: str, question: str, rating: int) -> None:
        """Store one answer in its own transaction, committed on return.

        Refused with an InputError: a question other than 'prompt'/'quality', a rating that is not
        an integer 1..5, an unknown rater or item, an item not assigned to this rater, an answer
        already given.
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
                a = conn.execute(select(assignments_t.c.shown_at).where(
                    assignments_t.c.rater_id == rater_id, assignments_t.c.item_id == item_id)).first()
                if a is None:
                    self._refuse_unassigned(conn, rater_id, item_id)
                conn.execute(insert(answers_t), [
                    dict(rater_id=rater_id, item_id=item_id, question=q, rating=r, shown_at=a.shown_at,
                         answered_at=now) for q, r in clean.items()])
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
    def _attention_results(self, conn) -> dict[str, bool]:
        """rater_id -> whether every attention-check answer they gave was the value asked for."""
        rows = conn.execute(select(answers_t.c.rater_id, answers_t.c.rating, items_t.c.expected)
                            .join(items_t, items_t.c.item_id == answers_t.c.item_id)
                            .where(items_t.c.kind == "attention")).all()
        out: dict[str, bool] = {}
        for rater, rating, expected in rows:
            out[rater] = out.get(rater, True) and rating == expected
        return out

    def rater_progress(self) -> list[dict]:
        """Per rater: rater_id, started, finished, items answered, items assigned, attention passed."""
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
        return [dict(rater_id=r.rater_id, started_at=r.created_at, finished_at=r.finished_at,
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
        """The ratings table of DESIGN.md, one dict per answer (columns RATING_COLUMNS)."""
        q = (select(answers_t.c.rater_id, answers_t.c.item_id, answers_t.c.question, answers_t.c.rating,
                    items_t.c.shape, items_t.c.source, items_t.c.trial, assignments_t.c.position,
                    answers_t.c.shown_at, answers_t.c.answered_at, items_t.c.kind, items_t.c.expected)
             .join(items_t, items_t.c.item_id == answers_t.c.item_id)
             .join(assignments_t, (assignments_t.c.rater_id == answers_t.c.rater_id)
                   & (assignments_t.c.item_id == answers_t.c.item_id))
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
                            rater_attention_passed=attention.get(r.rater_id)))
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
        return df.reset_index(drop=True)

    def export_csv(self, path: str | os.PathLike, **kw) -> int:
        """Write the ratings table to ``path`` atomically; returns the number of rows."""
        df = self.ratings_frame(**kw)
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
        return len(df)

    def dispose(self) -> None:
        self.engine.dispose()


class SqliteStore(SurveyStore):
    """A SQLite file: WAL journal, busy timeout, foreign keys on, writes take the lock at BEGIN."""

    def __init__(self, url: str, *, busy_timeout_s: float = 30.0):
        self.busy_timeout_s = float(busy_timeout_s)
        super().__init__(url)
        self._writer = self.engine.execution_options(sqlite_begin="IMMEDIATE")

    def _make_engine(self, url: str) -> Engine:
        u = make_url(url)
        if u.database and u.database != ":memory:" and not u.database.startswith("file:"):
            Path(u.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(u, connect_args={"timeout": self.busy_timeout_s})
        timeout_ms = int(self.busy_timeout_s * 1000)

        @event.listens_for(engine, "connect")
        def _on_connect(dbapi_conn, _record):  # our own BEGIN below; pysqlite's is switched off
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute(f"PRAGMA busy_timeout = {timeout_ms}")
            cur.execute("PRAGMA journal_mode = WAL")
            cur.execute("PRAGMA synchronous = FULL")
            cur.execute("PRAGMA foreign_keys = ON")
            cur.close()

        @event.listens_for(engine, "begin")
        def _on_begin(conn):
            mode = conn.get_execution_options().get("sqlite_begin", "DEFERRED")
            conn.exec_driver_sql(f"BEGIN {mode}")

        return engine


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
           "RATING_COLUMNS", "check_rating", "check_rater_id", "now_iso", "redact_url"]
