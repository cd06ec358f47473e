"""Each rater's random order of items: seeded by the bundle seed and the rater id, so reproducible.

Whatever the draw, an attention check is never the first item when there is a shape item to show
first (a rater's first impression is of a shape, and a check cannot open the survey).
"""

from __future__ import annotations

from typing import Collection, Sequence

from pipeline.common.seeding import make_rng


def shape_first(order: Sequence[str], attention: Collection[str] = ()) -> list[str]:
    """``order`` with a shape item at position 1: an attention item there swaps places with the
    first shape item after it (nothing changes when the order starts with a shape item or has none)."""
    out = list(order)
    if out and out[0] in attention:
        for k, item_id in enumerate(out):
            if item_id not in attention:
                out[0], out[k] = out[k], out[0]
                break
    return out


def item_order(item_ids: Sequence[str], bundle_seed: int, rater_id: str, *,
               attention: Collection[str] = ()) -> list[str]:
    """The order in which ``rater_id`` sees ``item_ids`` (``attention``: which of them are checks).

    The ids are sorted first, so the result depends only on the set of items, the bundle seed and
    the rater id: the same rater always gets the same order, and two raters almost surely differ.
    An attention item never comes first when a shape item exists (``shape_first``).
    """
    ids = sorted(set(item_ids))
    if len(ids) != len(item_ids):
        raise ValueError("item ids must be unique")
    perm = make_rng(int(bundle_seed), "survey-order", str(rater_id)).permutation(len(ids))
    return shape_first([ids[int(i)] for i in perm], set(attention))
