"""Named recipes: the settings a config starts from, as data.

Every config dataclass's field defaults are its ``default`` recipe (this project's, chosen on
validation scenes and held-out pairs). A class whose settings differ in the paper declares them
once::

    RECIPES: ClassVar[dict[str, dict[str, Any]]] = {"paper": {"lam": 0.06, ...}}

``with_recipe(cfg, "paper")`` applies those values to ``cfg`` and to every config section inside
it, keeping everything the recipe does not name (a run's scale: epochs, queries, seeds).

A composed config (a job's, the pipeline's, an experiment's) sets a section to other values than
its recipe's only through :func:`section`, which records the deviation in the field's metadata:
``align: AlignConfig = section(AlignConfig, epochs=3, updates_per_epoch=1_000)``. So the
deviations of every preset and experiment from the shared recipe can be listed and tested
(``declared_overrides``), and nothing else differs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

from enquery.errors import InvalidInputError

T = TypeVar("T")

RECIPE_NAMES = ("default", "paper")
OVERRIDES_KEY = "enquery_overrides"


def _check(name: str) -> None:
    if name not in RECIPE_NAMES:
        raise InvalidInputError(f"unknown recipe {name!r}; choose one of {list(RECIPE_NAMES)}")


def recipe_values(cls: type, name: str) -> dict[str, Any]:
    """The field values the recipe ``name`` gives ``cls`` beyond its defaults (its own fields
    only, not its sections')."""
    _check(name)
    table: Mapping[str, Mapping[str, Any]] = getattr(cls, "RECIPES", {})
    return dict(table.get(name, {}))


def with_recipe(cfg: T, name: str) -> T:
    """``cfg`` with the recipe ``name`` applied to it and, recursively, to its sections."""
    _check(name)
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"with_recipe needs a config dataclass instance, got {cfg!r}")
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            changes[f.name] = with_recipe(value, name)
    changes.update(recipe_values(type(cfg), name))
    return dataclasses.replace(cfg, **changes)


def section(cls: type[T], **overrides: Any) -> Any:
    """A dataclass field holding a ``cls`` section: its recipe's defaults, with ``overrides``
    (recorded, so that tests and the docs can show every deviation from the recipe)."""
    for key in overrides:
        if key not in {f.name for f in dataclasses.fields(cls)}:  # type: ignore[arg-type]
            raise TypeError(f"{cls.__name__} has no field {key!r}")
    return dataclasses.field(default_factory=lambda: cls(**overrides),
                             metadata={OVERRIDES_KEY: dict(overrides)})


def scale_fields(cls: type) -> frozenset[str]:
    """The fields of ``cls`` that set a run's scale (threads, seeds), not its outcome: the only
    ones a command may set in a section beside the recipe (``cls.SCALE_FIELDS``)."""
    return frozenset(getattr(cls, "SCALE_FIELDS", ()))


def recipe_deviations(cls: type) -> dict[str, dict[str, Any]]:
    """Each section of the composed config ``cls`` -> its declared overrides of outcome fields
    (those beyond :func:`scale_fields`): what makes it run another recipe than the shared one."""
    out: dict[str, dict[str, Any]] = {}
    for f in dataclasses.fields(cls):
        if f.default_factory is dataclasses.MISSING:
            continue
        value = f.default_factory()
        if dataclasses.is_dataclass(value):
            scale = scale_fields(type(value))
            out[f.name] = {k: v for k, v in f.metadata.get(OVERRIDES_KEY, {}).items()
                           if k not in scale}
    return out


def declared_overrides(cls: type) -> dict[str, dict[str, Any]]:
    """Each section field of the composed config ``cls`` -> the values it sets beyond the
    section's recipe (empty for a section left at its recipe)."""
    out: dict[str, dict[str, Any]] = {}
    for f in dataclasses.fields(cls):
        if f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
            if dataclasses.is_dataclass(value):
                out[f.name] = dict(f.metadata.get(OVERRIDES_KEY, {}))
    return out
