"""Command-line options generated from a job's config dataclass: no option is written by hand.

``config_command(app, "align", AlignJob())`` registers a command whose options are the
function's own (its inputs, outputs and run controls: paths, ``--overwrite``, ``--workers``)
plus one option per field of the job's config and ``--recipe``. The spelling rule, one for
every command: an option is the field's dotted path in the job's config, each part in
kebab-case (``--align.updates-per-epoch``, ``--evaluation.seed``, ``--runs``); every such option
takes a value (``--table.enabled true``, ``--align.step-cost-quantile none``,
``--queries 15,60``). The same config class sits under the same section name in every job, so
a setting is spelled the same wherever it can be set. Values are parsed and validated by the
config itself (``enquery.configuration``), so the command line, the pipeline and the Python API
refuse the same things with the same message. Help texts are the fields' source comments.

The function receives ``config``: ``ConfigArgs`` (the recipe and the options given), whose
``build(base)`` makes the job's config.
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import typer

from enquery.configuration import apply_overrides, field_help
from enquery.recipes import RECIPE_NAMES, with_recipe

T = TypeVar("T")
_PREFIX = "cfg__"  # the parameter names of generated options (never a hand-written one's)
RECIPE_HELP = ("The named recipe the settings start from: 'default' (this project's, chosen on "
               "validation scenes) or 'paper' (the paper's literal settings at this job's scale).")


@dataclass(frozen=True)
class ConfigArgs:
    """What the command line said about the job's config: the recipe and the fields given (as
    their text, by dotted path)."""

    recipe: str = "default"
    overrides: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def build(self, base: T) -> T:
        """``base`` under the recipe, with the given fields set."""
        return apply_overrides(with_recipe(base, self.recipe), dict(self.overrides))


def option_name(path: str) -> str:
    """``align.updates_per_epoch`` -> ``--align.updates-per-epoch`` (the one spelling rule)."""
    return "--" + ".".join(part.replace("_", "-") for part in path.split("."))


def _type_text(tp: Any) -> str:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is tuple:
        return f"{_type_text(args[0] if args else str)},..."
    if origin in (typing.Union, __import__("types").UnionType):
        return "|".join("none" if a is type(None) else _type_text(a) for a in args)
    if origin is typing.Literal:
        return "|".join(str(a) for a in args)
    return {int: "INT", float: "FLOAT", bool: "BOOL", str: "TEXT"}.get(tp, str(tp))


def show_value(value: Any) -> str:
    """A field's value as the command line spells it."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return ",".join(show_value(v) for v in value)
    return str(value)


@dataclass(frozen=True)
class ConfigOption:
    """One generated option: a leaf field of the job's config."""

    path: str  # dotted field path in the job's config
    type_text: str
    default: Any  # the value in the config the help shows (the default recipe's)
    help: str

    @property
    def name(self) -> str:
        return option_name(self.path)

    @property
    def param(self) -> str:
        return _PREFIX + self.path.replace(".", "__")


def config_options(cfg: Any, prefix: str = "", skip: tuple[str, ...] = ()) -> list[ConfigOption]:
    """Every leaf field of the config instance ``cfg`` as an option (``skip``: dotted paths a
    command sets by itself, such as the pipeline's ``name``)."""
    out: list[ConfigOption] = []
    hints = typing.get_type_hints(type(cfg))
    docs = field_help(type(cfg))  # type: ignore[arg-type]
    for f in dataclasses.fields(cfg):
        path = prefix + f.name
        value = getattr(cfg, f.name)
        if path in skip:
            continue
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out += config_options(value, path + ".", skip)
        else:
            out.append(ConfigOption(path, _type_text(hints[f.name]), value,
                                    docs.get(f.name, "")))
    return out


def _help_text(opt: ConfigOption) -> str:
    text = f"{opt.help} " if opt.help else ""
    # Square brackets would be read as rich markup: escape them.
    return (text + f"[default: {show_value(opt.default)}]").replace("[", "\\[")


def _parameters(options: list[ConfigOption], panel: str) -> list[inspect.Parameter]:
    params = [inspect.Parameter(
        "recipe", inspect.Parameter.KEYWORD_ONLY, annotation=str,
        default=typer.Option("default", "--recipe", help=RECIPE_HELP, rich_help_panel=panel,
                             metavar="|".join(RECIPE_NAMES)))]
    # One help panel per config section (``--align.*``, ``--reward.*``, ...) after the job's
    # own top-level fields, so that a long help reads by section.
    options = sorted(options, key=lambda o: "." in o.path)
    for opt in options:
        section = opt.path.split(".")[0] if "." in opt.path else None
        params.append(inspect.Parameter(
            opt.param, inspect.Parameter.KEYWORD_ONLY, annotation=typing.Optional[str],  # noqa: UP045
            default=typer.Option(None, opt.name, help=_help_text(opt), metavar=opt.type_text,
                                 show_default=False,
                                 rich_help_panel=f"Settings: {option_name(section)}.*"
                                 if section else panel)))
    return params


def config_command(parent: typer.Typer, name: str | None, job: Any, *,
                   skip: tuple[str, ...] = (), **command_kw: Any) -> Callable[[Callable[..., T]],
                                                                                Callable[..., T]]:
    """Register the decorated function as command ``name`` of ``parent`` with one option per
    field of the config instance ``job`` (whose values the help shows as defaults) and
    ``--recipe``; the function gets them as ``config: ConfigArgs``."""
    options = config_options(job, skip=skip)
    panel = f"Settings ({type(job).__name__}; any field, one value each)"

    def decorate(func: Callable[..., T]) -> Callable[..., T]:
        signature = inspect.signature(func)
        hints = typing.get_type_hints(func)
        own = [p.replace(annotation=hints.get(p.name, p.annotation))
               for p in signature.parameters.values() if p.name != "config"]
        params = own + _parameters(options, panel)

        def command(**kwargs: Any) -> T:
            recipe = kwargs.pop("recipe")
            given = {opt.path: kwargs.pop(opt.param) for opt in options}
            args = ConfigArgs(recipe, {k: v for k, v in given.items() if v is not None})
            return func(config=args, **kwargs)

        command.__name__ = func.__name__
        command.__doc__ = func.__doc__
        command.__module__ = func.__module__
        command.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
        command.__annotations__ = {p.name: p.annotation for p in params}
        command.config_options = options  # type: ignore[attr-defined]  # for tests and docs
        command.config_job = job  # type: ignore[attr-defined]
        parent.command(name, **command_kw)(command)
        return func

    return decorate
