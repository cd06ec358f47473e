"""Balanced assignment: which shape items a new rater gets when each rater sees only K of them.

The rule (``balanced_order``): the K shape items with the fewest *live* assignments, ties broken by a
generator seeded with the bundle seed and the rater id, plus every attention item; the order is
shuffled with the same generator and starts with a shape item. An assignment is live when its rater
finished, was active (registered, shown an item, answered) within the timeout, or answered that item;
a started, unfinished rater idle longer releases the items they have not answered (they stop
counting, though that rater may still come back and answer them). With raters arriving one at a
time (the store serialises the choice) every item's count stays within 1 of every other's.

Pure functions only: the store reads the counts and writes the rows.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Collection, Iterable, Mapping, Sequence

from pipeline.common.errors import InputError
from pipeline.common.seeding import make_rng

from .ordering import item_order, shape_first

DEFAULT_TIMEOUT_S = 3600.0
STATUSES = ("answered", "pending", "released")  # an assignment in the design table


@dataclass
class DesignConfig:
    """How items are assigned: ``items_per_rater`` shape items per rater (None: all of them) and the
    idle time after which an unfinished rater's unanswered items are released."""

    items_per_rater: int | None = None
    assignment_timeout_s: float = DEFAULT_TIMEOUT_S

    def validate(self, source: str = "bundle config") -> "DesignConfig":
        """This config if ``items_per_rater`` is None or an integer >= 1 and the timeout a positive
        number; otherwise an InputError naming the field."""
        k = self.items_per_rater
        if k is not None and (isinstance(k, bool) or not isinstance(k, int) or k < 1):
            raise InputError("must be an integer of 1 or more (or absent: every item)", file=source,
                             field="items_per_rater", value=k)
        t = self.assignment_timeout_s
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not t > 0 or t != t:
            raise InputError("must be a positive number of seconds", file=source, field="assignment_timeout_s",
                             value=t)
        self.assignment_timeout_s = float(t)
        return self

    @classmethod
    def from_mapping(cls, data: Mapping, source: str = "bundle config") -> "DesignConfig":
        """The design fields of a bundle config (missing ones take their defaults)."""
        k = data.get("items_per_rater")
        t = data.get("assignment_timeout_s")
        return cls(items_per_rater=k, assignment_timeout_s=DEFAULT_TIMEOUT_S if t is None else t).validate(source)


def cutoff_iso(now_iso: str, timeout_s: float) -> str:
    """The ISO time ``timeout_s`` before ``now_iso``, in the same format (so strings compare as times)."""
    then = datetime.fromisoformat(now_iso) - timedelta(seconds=float(timeout_s))
    return then.isoformat(timespec="milliseconds")


def is_live(finished: bool, last_active: str | None, answered: bool, cutoff: str) -> bool:
    """Whether an assignment still counts: its rater finished, was active at or after ``cutoff``
    (ISO), or answered the item."""
    return finished or answered or (last_active is not None and last_active >= cutoff)


def live_counts(assignments: Iterable[tuple[str, str]], *, finished: Collection[str],
                last_active: Mapping[str, str | None], answered: Collection[tuple[str, str]],
                cutoff: str) -> Counter:
    """item_id -> number of live assignments among ``assignments`` ((rater_id, item_id) pairs)."""
    counts: Counter = Counter()
    for rater, item in assignments:
        if is_live(rater in finished, last_active.get(rater), (rater, item) in answered, cutoff):
            counts[item] += 1
    return counts


def choose_items(shape_ids: Sequence[str], counts: Mapping[str, int], k: int, rng) -> list[str]:
    """The ``k`` ids of ``shape_ids`` with the fewest ``counts``, ties broken by ``rng``."""
    ids = sorted(shape_ids)
    ties = rng.random(len(ids))
    ranked = sorted(range(len(ids)), key=lambda n: (int(counts.get(ids[n], 0)), float(ties[n])))
    return [ids[n] for n in ranked[:k]]


def balanced_order(shape_ids: Sequence[str], attention_ids: Sequence[str], counts: Mapping[str, int],
                   items_per_rater: int | None, bundle_seed: int, rater_id: str) -> list[str]:
    """A new rater's item order: all items (``item_order``) when ``items_per_rater`` is None or not
    below the number of shape items, else ``items_per_rater`` least-assigned shape items plus every
    attention item, shuffled, a shape item first."""
    attention = sorted(attention_ids)
    if items_per_rater is None or items_per_rater >= len(shape_ids):
        return item_order([*shape_ids, *attention], bundle_seed, rater_id, attention=attention)
    rng = make_rng(int(bundle_seed), "survey-assign", str(rater_id))
    chosen = sorted(choose_items(shape_ids, counts, int(items_per_rater), rng)) + attention
    return shape_first([chosen[int(i)] for i in rng.permutation(len(chosen))], set(attention))


def assignment_status(answered: bool, live: bool) -> str:
    """'answered' (every question answered), 'pending' (still counts) or 'released' (timed out)."""
    return "answered" if answered else "pending" if live else "released"
