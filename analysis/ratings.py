"""Load and validate the ratings table of DESIGN.md (one row per answer).

Required columns: ``rater_id, item_id, question, rating``; optional: ``shape, source, trial,
position, shown_at, answered_at``. ``question`` is ``prompt`` or ``quality``; ``rating`` is an
integer 1..5 (``"3"`` and ``"3.0"`` are read as 3; ``3.5``, ``0``, ``7``, ``x`` or a blank are errors).

Rows are numbered as a person counts them under the header: row 1 is the first line below the
header. Every problem raises :class:`InputError` as ``"<file>: row <n>, column '<col>': <problem>"``.
An items table (``item_id, shape, source``) supplies shape and source when the ratings lack them.
Attention-check answers of a survey export (``attention_check`` true, or source
``attention-check``) are not ratings of shapes: they are dropped, and their number is kept in
``df.attrs["attention_rows_dropped"]``.
"""

from __future__ import annotations

import re
from pathlib import Path

from pipeline.common.errors import InputError

from pipeline.trial.ratings import ATTENTION_SOURCE, ITEM_COLUMNS, QUESTIONS, REQUIRED, SCALE


def where(path: str | Path, row: int | str, column: str, problem: str) -> InputError:
    """The one-line error ``"<file>: row <n>, column '<col>': <problem>"``."""
    row_text = row if isinstance(row, str) else f"row {row}"
    return InputError(f"{path}: {row_text}, column '{column}': {problem}")


def read_csv_strings(path: str | Path):
    """Read a CSV with every cell as a stripped string ('' for blank); a missing file is an InputError."""
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", file=str(path))
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError("empty file: no header row", file=str(path)) from None
    except (pd.errors.ParserError, UnicodeDecodeError) as e:
        raise InputError(f"not a readable CSV: {str(e).splitlines()[0]}", file=str(path)) from None
    if not isinstance(df.index, pd.RangeIndex):  # rows with one field more than the header: pandas
        # would take the first column as the index and shift every value one column left
        raise InputError("row 1: the rows have more fields than the header row (a trailing comma on "
                         "each row?)", file=str(path))
    df.columns = [str(c).strip() for c in df.columns]
    return df.apply(lambda col: col.str.strip())


def require_columns(df, path: str | Path, columns: tuple[str, ...]) -> None:
    """Raise naming the first required column missing from ``df``'s header."""
    for col in columns:
        if col not in df.columns:
            raise where(path, "header row", col,
                        f"required column is missing (found: {', '.join(map(str, df.columns)) or 'none'})")


_RATING = re.compile(r"\+?([0-9]+)(?:\.0*)?")  # ASCII digits only: '3', '3.0', '+3'


def _parse_rating(text: str) -> int | None:
    """The integer a rating cell holds, or None: only ASCII digits with an optional '.0' count
    ('3', '3.0'); float() would also take '1e0', '1_0', fullwidth or Arabic-Indic digits."""
    m = _RATING.fullmatch(text)
    return int(m.group(1)) if m else None


def _validated_ratings(df, path: str | Path):
    """The ``rating`` column as int64, every row checked; the first bad row (top to bottom, and within a
    row the columns rater_id, item_id, question, rating) raises its one-line error.

    Vectorised: a per-row Python loop took 12 s on a million rows (bench/bench_analysis.py).
    """
    import numpy as np

    parsed = df["rating"].str.extract(rf"^(?:{_RATING.pattern})\Z", expand=False)  # NaN: not digits[.0]
    values = parsed.astype("float64")  # digits only: exact for any rating-sized integer
    checks = [
        ("rating-blank-rater", df["rater_id"].eq("").to_numpy()),
        ("rating-blank-item", df["item_id"].eq("").to_numpy()),
        ("question", ~df["question"].isin(QUESTIONS).to_numpy()),
        ("rating-parse", values.isna().to_numpy()),
        ("rating-range", ~values.isin([float(v) for v in SCALE]).to_numpy()),
    ]
    firsts = [(int(bad.nonzero()[0][0]), order) for order, (_, bad) in enumerate(checks) if bad.any()]
    if firsts:
        k, order = min(firsts)
        n, kind = k + 1, checks[order][0]
        if kind == "rating-blank-rater":
            raise where(path, n, "rater_id", "blank rater_id")
        if kind == "rating-blank-item":
            raise where(path, n, "item_id", "blank item_id")
        if kind == "question":
            question = df["question"].iloc[k]
            raise where(path, n, "question", f"unknown question {question!r}; valid: {', '.join(QUESTIONS)}")
        text = df["rating"].iloc[k]
        if kind == "rating-parse":
            raise where(path, n, "rating", f"{text!r} is not an integer rating 1..5")
        raise where(path, n, "rating", f"{_parse_rating(text)} is outside 1..5")
    return values.to_numpy().astype(np.int64)


def load_ratings(path: str | Path, *, items: str | Path | None = None):
    """Read and validate a ratings CSV; returns a pandas DataFrame with ``rating`` as int.

    With ``items`` (a CSV ``item_id, shape, source``) shape and source come from that mapping; a
    ratings row that also carries a different non-blank shape or source is an error.
    Duplicate answers (same rater, item and question) are an error: alpha needs one value per cell.
    """
    df = read_csv_strings(path)
    require_columns(df, path, REQUIRED)
    attention = df["source"].eq(ATTENTION_SOURCE) if "source" in df.columns else df["rater_id"].isna()
    if "attention_check" in df.columns:
        attention |= df["attention_check"].str.lower().isin(("true", "1", "yes"))
    if len(df) == 0:
        raise where(path, "row 1", "rating", "the table has no rows")
    df["rating"] = _validated_ratings(df, path)
    dropped = int(attention.sum())
    df = df[~attention.to_numpy()].copy()
    if len(df) == 0:
        raise where(path, "all rows", "attention_check", "every row is an attention check; no ratings of shapes")
    dup = df.duplicated(subset=["rater_id", "item_id", "question"], keep="first")
    if dup.any():
        r = df[dup.to_numpy()].iloc[0]
        n = int(r.name) + 1
        raise where(path, n, "rater_id", f"rater {r['rater_id']!r} answered question {r['question']!r} "
                                         f"for item {r['item_id']!r} twice")
    if items is not None:
        df = _join_items(df, path, items)
    _one_shape_and_source_per_item(df, path)
    for col in ("shape", "source"):
        if col in df.columns:
            blank = df.index[df[col] == ""]
            if len(blank):
                raise where(path, int(blank[0]) + 1, col, f"blank {col} (give it here or with --items)")
    df.attrs["attention_rows_dropped"] = dropped
    return df


def _one_shape_and_source_per_item(df, path: str | Path) -> None:
    """An item is one sculpture: every row of it must give the same shape and source."""
    for col in ("shape", "source"):
        if col not in df.columns:
            continue
        first = df.groupby("item_id", sort=False)[col].transform("first")
        bad = df[col].ne(first).to_numpy()
        if bad.any():
            k = int(bad.nonzero()[0][0])
            idx, item, value, seen = df.index[k], df["item_id"].iloc[k], df[col].iloc[k], first.iloc[k]
            raise where(path, int(idx) + 1, col, f"item {item!r} has {col} {value!r} here and {seen!r} "
                                                 "on an earlier row")


def load_items(path: str | Path) -> dict[str, dict[str, str]]:
    """Read an items CSV ``item_id, shape, source`` into {item_id: {"shape", "source"}}."""
    df = read_csv_strings(path)
    require_columns(df, path, ITEM_COLUMNS)
    out: dict[str, dict[str, str]] = {}
    for n, rec in enumerate(df.to_dict("records"), start=1):
        for col in ITEM_COLUMNS:
            if rec[col] == "":
                raise where(path, n, col, f"blank {col}")
        if rec["item_id"] in out:
            raise where(path, n, "item_id", f"item {rec['item_id']!r} is listed twice")
        out[rec["item_id"]] = {"shape": rec["shape"], "source": rec["source"]}
    return out


def _join_items(df, path: str | Path, items_path: str | Path):
    mapping = load_items(items_path)
    for col in ("shape", "source"):
        mapped = []
        owns = df[col] if col in df.columns else [""] * len(df)
        for idx, item, own in zip(df.index, df["item_id"], owns):
            n = int(idx) + 1
            if item not in mapping:
                raise where(path, n, "item_id", f"item {item!r} is not in the items table {items_path}")
            value = mapping[item][col]
            if own not in ("", value):
                raise where(path, n, col, f"{own!r} disagrees with the items table {items_path} ({value!r})")
            mapped.append(value)
        df[col] = mapped
    return df


def has_groups(df) -> bool:
    """Whether the ratings carry shape and source (needed for Table 2 and the Welch tests)."""
    return "shape" in df.columns and "source" in df.columns
