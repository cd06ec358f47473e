"""A small name -> factory registry, one per family of interchangeable parts, and a catalogue of named
records (metrics, scores) kept in registration order."""

from __future__ import annotations

from typing import Callable, Generic, TypeVar

from .errors import InputError

T = TypeVar("T")


class Registry(Generic[T]):
    """Maps names to factories; unknown names fail with the list of valid ones.

    >>> worlds = Registry("clay world")
    >>> @worlds.register("sim")
    ... def make_sim(**kw): ...
    """

    def __init__(self, family: str):
        self.family = family
        self._items: dict[str, Callable[..., T]] = {}

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        def deco(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self._items:
                raise ValueError(f"{self.family} '{name}' is registered twice")
            self._items[name] = factory
            return factory

        return deco

    def get(self, name: str) -> Callable[..., T]:
        try:
            return self._items[name]
        except KeyError:
            raise InputError(
                f"unknown {self.family} '{name}'. Available: {', '.join(self.names())}"
            ) from None

    def create(self, name: str, /, **kwargs) -> T:
        return self.get(name)(**kwargs)

    def names(self) -> list[str]:
        return sorted(self._items)

    def __contains__(self, name: str) -> bool:
        return name in self._items


R = TypeVar("R")


class Catalog(Generic[R]):
    """Named records (each has a ``name``), kept in registration order: the order of table columns or
    of the steps that run them. Unknown names fail with the list of valid ones; a name twice is an error.
    (Registry holds factories to call; a Catalog holds the records themselves: metrics, scores.)
    """

    def __init__(self, family: str):
        self.family = family
        self._items: dict[str, R] = {}

    def register(self, item: R) -> R:
        name = getattr(item, "name")
        if name in self._items:
            raise ValueError(f"{self.family} '{name}' is registered twice")
        self._items[name] = item
        return item

    def get(self, name: str) -> R:
        try:
            return self._items[name]
        except KeyError:
            raise InputError(f"unknown {self.family} '{name}'. Available: {', '.join(self._items)}") from None

    def names(self) -> tuple[str, ...]:
        return tuple(self._items)

    def __contains__(self, name: str) -> bool:
        return name in self._items

    def __iter__(self):
        return iter(list(self._items.values()))
