"""One config vocabulary: frozen dataclasses are the only source of defaults.

``apply_overrides(cfg, {"align.lam": "0.1"})`` returns a copy of a (nested) config dataclass
with dotted fields replaced, each value parsed to the field's declared type; every error names
the field. ``config_fields(cfg)`` lists every dotted field with its type and value (the help of
``enquery pipeline``), ``parse_override_args`` reads ``--align.lam 0.1`` / ``--align.lam=0.1``
style command-line arguments, and ``from_dict`` rebuilds a config from its ``asdict`` form (a
run folder's resolved config).
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import json
import math
import sys
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from enquery.errors import InvalidInputError

T = TypeVar("T")


class ConfigError(InvalidInputError):
    """An override names no field, or its value does not parse as the field's type."""


def _hints(cls: type) -> dict[str, Any]:
    """The declared types of the dataclass ``cls``'s fields (class constants left out)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in typing.get_type_hints(cls).items() if k in names}


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _parse(text: str, tp: Any, name: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(tp)
        if type(None) in options and text.strip().lower() in ("none", "null", ""):
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _parse(text, option, name)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError("; ".join(errors))
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if text not in allowed:
            raise ConfigError(f"{name}: {text!r} is not one of {list(allowed)}")
        return text
    if origin is tuple:
        args = typing.get_args(tp)
        inner = args[0] if args else str
        parts = [p for p in text.replace("(", "").replace(")", "").split(",") if p.strip()]
        return tuple(_parse(p.strip(), inner, name) for p in parts)
    if tp is bool:
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{name}: {text!r} is not a boolean (true/false)")
    if tp is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{name}: {text!r} is not an integer") from None
    if tp is float:
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"{name}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise ConfigError(f"{name}: {text!r} is not a finite number")
        return value
    if tp is str:
        return text
    raise ConfigError(f"{name}: fields of type {tp} cannot be set from the command line")


def _coerce(value: Any, tp: Any, name: str) -> Any:
    """A JSON value (from ``asdict``) back to the field's type."""
    if _is_dataclass_type(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{name}: expected a mapping for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, prefix=f"{name}.")
    origin = typing.get_origin(tp)
    if origin is tuple and isinstance(value, list | tuple):
        args = typing.get_args(tp)
        return tuple(_coerce(v, args[0] if args else Any, name) for v in value)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        for option in typing.get_args(tp):
            if option is not type(None):
                try:
                    return _coerce(value, option, name)
                except (ConfigError, TypeError, ValueError):
                    continue
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Rebuild ``cls`` from ``dataclasses.asdict`` output; unknown keys are an error, and an
    :func:`added_field` the record lacks takes the value it was recorded under."""
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: no such field in {cls.__name__}")
    kwargs = {k: _coerce(v, hints[k], prefix + k) for k, v in data.items()}
    # A record written before an added field existed had the behaviour it was added with, not
    # today's default (which may have changed since).
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.name not in data and f.metadata.get(KEY_WHEN_SET):
            kwargs[f.name] = f.metadata["recorded"]
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: {exc}") from exc


def apply_overrides(cfg: T, overrides: Mapping[str, str] | Iterable[tuple[str, str]]) -> T:
    """``cfg`` with each dotted field set from its text value. Every value is parsed first and
    each dataclass is rebuilt once with all of its new fields, so fields validated together
    (e.g. a count and the list it must belong to) may be given in any order."""
    items = overrides.items() if isinstance(overrides, Mapping) else overrides
    tree: dict[str, Any] = {}
    for key, text in items:
        node, path = tree, key.split(".")
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{key}: {part} is not a config section")
            node = child
        node[path[-1]] = (text, key)
    return _apply(cfg, tree, "")


def _apply(cfg: Any, tree: dict[str, Any], prefix: str) -> Any:
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise ConfigError(f"{prefix.rstrip('.')}: is not a config section")
    hints = _hints(type(cfg))
    changes: dict[str, Any] = {}
    for head, sub in tree.items():
        full = prefix + head
        if head not in hints:
            choices = ", ".join(sorted(hints))
            raise ConfigError(f"{full}: no field {head!r} in {type(cfg).__name__} (fields: {choices})")
        if isinstance(sub, dict):
            changes[head] = _apply(getattr(cfg, head), sub, full + ".")
        elif _is_dataclass_type(hints[head]):
            raise ConfigError(f"{full}: is a section; set one of its fields, e.g. {full}.<field>")
        else:
            changes[head] = _parse(sub[0], hints[head], sub[1])
    try:
        return dataclasses.replace(cfg, **changes)
    except (TypeError, ValueError) as exc:
        shown = " ".join(f"{prefix}{k}" for k in changes)
        raise ConfigError(f"{shown}: {exc}") from exc


def config_fields(cfg: Any, prefix: str = "") -> list[tuple[str, str, Any]]:
    """Every settable dotted field: (name, type name, current value)."""
    out: list[tuple[str, str, Any]] = []
    hints = _hints(type(cfg))
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out += config_fields(value, prefix + f.name + ".")
        else:
            tp = hints[f.name]
            out.append((prefix + f.name, getattr(tp, "__name__", str(tp).replace("typing.", "")),
                        value))
    return out


def parse_override_args(args: list[str]) -> dict[str, str]:
    """``["--align.lam", "0.1", "--queries.enq=30"]`` -> ``{"align.lam": "0.1", ...}``."""
    out: dict[str, str] = {}
    i = 0
    while i < len(args):
        arg = args[i]
        if not arg.startswith("--") or len(arg) == 2:
            raise ConfigError(f"{arg!r}: expected --section.field VALUE")
        key, eq, value = arg[2:].partition("=")
        if not eq:
            if i + 1 >= len(args):
                raise ConfigError(f"{arg}: missing value")
            value = args[i + 1]
            i += 1
        out[key.replace("-", "_")] = value
        i += 1
    return out


@functools.cache
def _parsed_source(filename: str) -> tuple[list[str], ast.Module] | None:
    """A source file's lines and syntax tree, read once however many classes it holds (the
    command line reads the help of some fifty config classes: ``inspect.getsource`` would parse
    each class's module again for every class)."""
    try:
        text = Path(filename).read_text()
    except OSError:
        return None
    return text.splitlines(), ast.parse(text)


@functools.cache
def field_help(cls: type) -> dict[str, str]:
    """Each field of the config class ``cls`` -> the comment that documents it in the source:
    the comment lines right above the field and the comment at the end of its line (the help
    text of its command-line option). Fields without a comment are absent."""
    filename = getattr(sys.modules.get(cls.__module__), "__file__", None)
    parsed = _parsed_source(filename) if filename else None
    if parsed is None:
        return {}
    lines, tree = parsed
    node = next((n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)
                 and n.name == cls.__name__), None)
    out: dict[str, str] = {}
    for field_node in node.body if node is not None else []:
        if not (isinstance(field_node, ast.AnnAssign) and isinstance(field_node.target, ast.Name)):
            continue
        above: list[str] = []
        row = field_node.lineno - 2
        while row >= 0 and lines[row].strip().startswith("#"):
            text = lines[row].strip().lstrip("#").strip()
            if not text.endswith(":"):  # "# Beyond the paper:" heads a group of fields
                above.insert(0, text)
            row -= 1
        trailing = [_comment(lines[r])
                    for r in range(field_node.lineno - 1, field_node.end_lineno or 0)]
        text = " ".join(part for part in (*above, *trailing) if part)
        if text:
            out[field_node.target.id] = text
    return out


def _comment(line: str) -> str:
    """The ``# comment`` at the end of a source line ('' for none; '#' inside strings kept)."""
    import io
    import tokenize

    try:
        for token in tokenize.generate_tokens(io.StringIO(line.strip() + "\n").readline):
            if token.type == tokenize.COMMENT:
                return token.string.lstrip("#").strip()
    except (tokenize.TokenError, IndentationError, SyntaxError):
        pass
    return ""


KEY_WHEN_SET = "enquery_key_when_set"


_UNSET = object()


def added_field(default: Any, recorded: Any = _UNSET) -> Any:
    """A config field added after results were recorded under content keys: it enters a key
    (:func:`key_settings`) only when it is set to something other than ``recorded`` (the
    behaviour those records had; ``default`` unless the default changed later), so records
    made before it existed stay valid and a changed default never reuses them."""
    before = default if recorded is _UNSET else recorded
    return dataclasses.field(default=default, metadata={KEY_WHEN_SET: True, "recorded": before})


def key_settings(cfg: Any) -> dict[str, Any]:
    """``dataclasses.asdict(cfg)`` without the :func:`added_field` fields at their defaults: the
    settings a content key (a cell's, a stage's) is made of."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if f.metadata.get(KEY_WHEN_SET) and value == f.metadata.get("recorded", f.default):
            continue
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out[f.name] = key_settings(value)
        else:
            out[f.name] = json.loads(json.dumps(value, default=str)) if isinstance(
                value, tuple) else value
    return out


def to_json(cfg: Any) -> str:
    """A config dataclass as indented, key-sorted JSON."""
    return json.dumps(dataclasses.asdict(cfg), indent=2, sort_keys=True) + "\n"
