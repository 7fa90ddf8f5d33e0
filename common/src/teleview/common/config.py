"""Typed configuration loaded from YAML, validated on load; errors name the file and the key."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import msgspec
import yaml

T = TypeVar("T")


class UsageError(ValueError):
    """Bad input on the command line: the message names the flag, key or file. ``teleview`` prints it
    and exits with 2 (defined here, not in ``cli``, so that it is one class when ``cli`` runs as
    ``__main__``)."""


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file and the offending key."""


def _key_of(error: msgspec.ValidationError) -> tuple[str, str]:
    """Split msgspec's ``"<problem> - at `$.a.b`"`` into ("a.b", "<problem>")."""
    text = str(error)
    problem, sep, where = text.rpartition(" - at `")
    if not sep:
        return "(top level)", text
    key = where.rstrip("`").removeprefix("$").removeprefix(".") or "(top level)"
    return key, problem


def convert(data: object, kind: type[T], *, source: str = "<config>") -> T:
    """Build ``kind`` from plain data (dicts, lists, numbers), raising :class:`ConfigError` on bad input."""
    try:
        return msgspec.convert({} if data is None else data, kind)
    except msgspec.ValidationError as exc:
        key, problem = _key_of(exc)
        raise ConfigError(f"{source}: {key}: {problem}") from exc


def load_yaml(path: str | Path, kind: type[T]) -> T:
    """Read ``path`` as YAML and build ``kind`` from it (an empty file gives the defaults)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from exc
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{p}: (top level): expected a mapping, got {type(data).__name__}")
    return convert(data, kind, source=str(p))


S = TypeVar("S", bound=msgspec.Struct)


def overlay(section: S, flags: Any, *, name: str) -> S:
    """``section`` (of the config file, called ``name`` in it) with each flag given on the command line
    put over it: every attribute of ``flags`` (an ``argparse.Namespace``) named after one of the section's
    fields and not None. The result is checked by the section's own constraints; a bad flag is named
    (:class:`UsageError`), a bad file key as :func:`convert` names it."""
    given = {
        field: getattr(flags, field)
        for field in section.__struct_fields__
        if getattr(flags, field, None) is not None
    }
    if not given:
        return section
    data = msgspec.to_builtins(section) | msgspec.to_builtins(given)
    try:
        return msgspec.convert(data, type(section))
    except msgspec.ValidationError as exc:
        key, problem = _key_of(exc)
        field = key.split(".", maxsplit=1)[0].split("[", maxsplit=1)[0]
        if field in given:
            flag = "--" + field.replace("_", "-")
            raise UsageError(f"{flag} {_spelled(given[field])}: {problem}") from None
        raise ConfigError(f"{name}: {key}: {problem}") from exc


def replaced(section: S, *, name: str, **changes: Any) -> S:
    """``section`` with ``changes``, checked by the section's own constraints, as a file would be (a
    section built in code is not checked by msgspec); :class:`ConfigError` names the field."""
    data = msgspec.to_builtins(section) | msgspec.to_builtins(changes)
    try:
        return msgspec.convert(data, type(section))
    except msgspec.ValidationError as exc:
        key, problem = _key_of(exc)
        raise ConfigError(f"{name}: {key}: {problem}") from exc


def _spelled(value: object) -> str:
    if isinstance(value, tuple | list):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return str(msgspec.to_builtins(value))
