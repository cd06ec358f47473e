"""The survey's design: which rater was assigned which item (``sculpt survey export`` writes it beside
the ratings as ``<ratings>.design.csv``).

With ``--items-per-rater K`` each rater sees only part of the items, so a missing answer can mean
"not assigned" (missing by design) or "assigned and not answered" (dropout). The design table tells
the two apart: one row per assignment with ``rater_id, item_id, status`` (``answered``, ``pending`` or
``released``) and optionally ``position``, ``kind`` (``shape`` or ``attention``). Attention-check
assignments are left out of every count, as their answers are left out of the statistics.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from pipeline.common.errors import InputError

from .ratings import read_csv_strings, require_columns, where

REQUIRED = ("rater_id", "item_id", "status")
STATUSES = ("answered", "pending", "released")
DESIGN_SUFFIX = ".design.csv"


def design_path_for(ratings_path: str | Path) -> Path | None:
    """The design file a survey export wrote beside ``ratings_path`` (X.csv -> X.design.csv), if any."""
    p = Path(ratings_path)
    candidate = p.with_name(p.name[: -len(".csv")] + DESIGN_SUFFIX if p.name.endswith(".csv") else p.name + DESIGN_SUFFIX)
    return candidate if candidate.is_file() else None


def load_design(path: str | Path):
    """Read and validate a design table; returns a DataFrame of the shape-item assignments.

    Problems raise ``"<file>: row <n>, column '<col>': <problem>"``: a missing column, a blank id,
    an unknown status, or the same item assigned twice to one rater.
    """
    df = read_csv_strings(path)
    require_columns(df, path, REQUIRED)
    for n, (rater, item, status) in enumerate(zip(df["rater_id"], df["item_id"], df["status"]), start=1):
        if not rater:
            raise where(path, n, "rater_id", "blank rater_id")
        if not item:
            raise where(path, n, "item_id", "blank item_id")
        if status not in STATUSES:
            raise where(path, n, "status", f"{status!r} is not one of {', '.join(STATUSES)}")
    dup = df.duplicated(subset=["rater_id", "item_id"], keep="first")
    if dup.any():
        n = int(dup.to_numpy().nonzero()[0][0]) + 1
        raise where(path, n, "item_id", f"item {df['item_id'].iloc[n - 1]!r} is assigned twice to rater "
                                        f"{df['rater_id'].iloc[n - 1]!r}")
    if "kind" in df.columns:
        df = df[df["kind"].ne("attention")]
    return df.reset_index(drop=True)


@dataclass(frozen=True)
class DesignSummary:
    """Counts of a survey design (shape items only), as the report's methods state them."""

    raters: int
    items: int
    complete: bool  # every rater was assigned every item
    items_per_rater: tuple[int, int]  # (min, max) assignments per rater
    raters_per_item: tuple[int, int]  # (min, max) raters assigned each item, released ones excluded
    answered_per_item: tuple[int, int]  # (min, max) raters who answered each item
    released: int  # assignments given up by raters who went idle (not counted above)
    pending: int  # assignments neither answered nor released (raters still at work, or gone)

    def to_dict(self) -> dict:
        return asdict(self)

    def sentence(self) -> str:
        """One line for the report's methods."""
        if self.complete:
            head = f"Design: complete, each of {self.raters} raters was assigned all {self.items} items"
        else:
            lo, hi = self.items_per_rater
            head = (f"Design: incomplete, each of {self.raters} raters was assigned "
                    f"{lo if lo == hi else f'{lo}..{hi}'} of {self.items} items; items were assigned to "
                    f"{_span(self.raters_per_item)} raters")
        return (f"{head} and answered by {_span(self.answered_per_item)}; {self.pending} assignments pending, "
                f"{self.released} released after a timeout. Unassigned cells are missing by design in "
                "Krippendorff's alpha.")


def _span(pair: tuple[int, int]) -> str:
    lo, hi = pair
    return str(lo) if lo == hi else f"{lo}..{hi}"


def summarise(design, ratings=None, *, design_path: str | Path = "design", ratings_path: str | Path = "ratings"
              ) -> DesignSummary:
    """Counts of ``design``; with ``ratings`` also checks that every answer was assigned.

    An answer by a rater to an item the design does not assign to them is an InputError naming the
    ratings row, since then the two files do not belong together.
    """
    if ratings is not None and len(ratings):
        import pandas as pd

        assigned = pd.MultiIndex.from_arrays([design["rater_id"], design["item_id"]])
        answered = pd.MultiIndex.from_arrays([ratings["rater_id"], ratings["item_id"]])
        bad = ~answered.isin(assigned)
        if bad.any():
            k = int(bad.nonzero()[0][0])
            rater, item = ratings["rater_id"].iloc[k], ratings["item_id"].iloc[k]
            row = int(ratings.index[k]) + 1  # load_ratings keeps each row's place in the file
            raise InputError(f"{ratings_path}: row {row}: rater {rater!r} answered item {item!r}, which "
                             f"{design_path} does not assign to them")
    live = design[design["status"].ne("released")]
    per_rater = design.groupby("rater_id").size()
    per_item = live.groupby("item_id").size().reindex(sorted(set(design["item_id"])), fill_value=0)
    answered = design[design["status"].eq("answered")].groupby("item_id").size().reindex(per_item.index,
                                                                                          fill_value=0)
    n_items = int(design["item_id"].nunique())
    return DesignSummary(
        raters=int(design["rater_id"].nunique()), items=n_items,
        complete=bool(len(per_rater)) and int(per_rater.min()) == n_items,
        items_per_rater=_minmax(per_rater), raters_per_item=_minmax(per_item),
        answered_per_item=_minmax(answered),
        released=int(design["status"].eq("released").sum()), pending=int(design["status"].eq("pending").sum()))


def _minmax(counts) -> tuple[int, int]:
    return (int(counts.min()), int(counts.max())) if len(counts) else (0, 0)
