"""Configs are dataclasses; files and command lines become dataclasses here, with locked keys.

One precedence for every command: defaults < --config FILE < flags < --set KEY=VALUE (``layered``).
An unknown key is an error that lists the valid ones, so a typo fails loudly.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path
from typing import Any, TypeVar

from .errors import InputError

C = TypeVar("C")


def to_dict(cfg: Any) -> dict:
    """A plain-JSON dict of a (nested) dataclass config."""
    return dataclasses.asdict(cfg)


def json_form(value: Any) -> Any:
    """``value`` as it reads back from JSON: tuples become lists, inside dicts and lists too (so a config
    and the config.json written from it compare equal)."""
    if isinstance(value, dict):
        return {k: json_form(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_form(v) for v in value]
    return value


def with_defaults(record: dict, cls: type) -> dict:
    """A config ``record`` read back from a file, with the fields of dataclass ``cls`` it lacks (the file
    predates them) at their defaults; JSON form throughout."""
    return {**json_form(to_dict(cls())), **record}


def changed_fields(old: dict, new: dict, ignore: tuple[str, ...] = ()) -> list[str]:
    """Sorted dotted names of the fields whose JSON forms differ between two config dicts (nested dicts
    field by field, e.g. 'actions.epochs'); top-level names in ``ignore`` are not compared."""
    out: list[str] = []
    for k in sorted(set(old) | set(new)):
        if k in ignore:
            continue
        a, b = json_form(old.get(k)), json_form(new.get(k))
        if isinstance(a, dict) and isinstance(b, dict):
            out += [f"{k}.{sub}" for sub in changed_fields(a, b)]
        elif a != b:
            out.append(k)
    return out


def dotted_get(d: dict, name: str) -> Any:
    """The value at dotted ``name`` in nested dicts (None where a level is missing)."""
    for part in name.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


def from_dict(cls: type[C], data: dict, *, source: str = "config") -> C:
    """Build dataclass ``cls`` from ``data``; nested dataclass fields are built recursively."""
    if not isinstance(data, dict):
        raise InputError(f"expected an object for {cls.__name__}", file=source, value=data)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise InputError(
            f"unknown key(s) {', '.join(unknown)} for {cls.__name__}. Valid: {', '.join(fields)}", file=source
        )
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        ftype = hints.get(name)
        if dataclasses.is_dataclass(ftype) and isinstance(value, dict):
            value = from_dict(ftype, value, source=f"{source}:{name}")
        elif isinstance(value, list) and typing.get_origin(ftype) is tuple:
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def merge(cfg: C, overrides: dict | None, *, source: str = "command line") -> C:
    """A copy of ``cfg`` with ``overrides`` applied (dotted keys reach into nested configs)."""
    if not overrides:
        return cfg
    data = to_dict(cfg)
    for key, value in overrides.items():
        node = data
        parts = key.split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise InputError(f"unknown key '{key}'", file=source)
            node = node[p]
        if parts[-1] not in node:
            raise InputError(f"unknown key '{key}'. Valid: {', '.join(node)}", file=source)
        node[parts[-1]] = value
    return from_dict(type(cfg), data, source=source)


def load_json_config(cls: type[C], path: str | Path, *, section: str | None = None) -> C:
    """Load a dataclass config from a JSON file (locked keys). With ``section``, a file whose top level
    holds that key as an object (e.g. a trial.json's "config") is read from there."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("config file not found", file=str(path)) from None
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} (line {e.lineno})", file=str(path)) from None
    if section and isinstance(data, dict) and isinstance(data.get(section), dict):
        return from_dict(cls, data[section], source=f"{path}:{section}")
    return from_dict(cls, data, source=str(path))


def layered(cls: type[C], *, config_file: str | Path | None = None, flags: dict | None = None,
            sets: list[str] | tuple[str, ...] = (), section: str | None = None) -> C:
    """The config of a command line: ``cls``'s defaults < ``config_file`` < ``flags`` (dotted keys; a
    None value is a flag not given) < ``sets`` ('key=value' strings, values parsed as JSON)."""
    cfg = load_json_config(cls, config_file, section=section) if config_file else from_dict(cls, {})
    cfg = merge(cfg, {k: v for k, v in (flags or {}).items() if v is not None})
    return merge(cfg, dict(parse_override(s) for s in sets), source="--set")


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``key=value`` command-line override; the value is JSON when it parses as JSON."""
    if "=" not in text:
        raise InputError(f"override must be key=value", value=text)
    key, raw = text.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value
