"""Survey items and raters for storage tests that need no images: items built in memory, and a rater
who answers every assigned item (attention checks as asked)."""

from __future__ import annotations

from survey_app.bundle import Item


def make_items(n_shape: int, n_attention: int, *, shapes: tuple[str, ...] = ("X", "line", "chair"),
               expected: int | None = None) -> list[Item]:
    """n_shape shape items (ids 's...', shapes cycling, sources pipeline/oracle in turn) and n_attention
    checks (ids 'a...', asking for ``expected``, or 1..5 in turn when None)."""
    items = [Item(id=f"s{i:011x}", image=f"s{i}.png", shape=shapes[i % len(shapes)], prompt="a shape",
                  source=("pipeline", "oracle")[i % 2], trial=f"/trials/t{i}") for i in range(n_shape)]
    for i in range(n_attention):
        value = expected if expected is not None else i % 5 + 1
        items.append(Item(id=f"a{i:011x}", image=f"a{i}.png", shape="X", prompt="", source="attention-check",
                          trial="", kind="attention", expected=value, instruction=f"choose {value}"))
    return items


def complete(store, rater: str) -> None:
    """The rater answers every assigned item (attention checks as asked) and finishes."""
    expected = {it.id: it.expected for it in store.items() if it.kind == "attention"}
    for item in store.order(rater):
        store.mark_shown(rater, item)
        v = expected.get(item, 4)
        store.answer_item(rater, item, {"prompt": v, "quality": v})
    store.finish(rater)
