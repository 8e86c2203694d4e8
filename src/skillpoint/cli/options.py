"""Command-line options declared once, from the config dataclasses' fields and their docs.

``@options_from("stages", StageOptions)`` gives a Typer command one ``--option`` per field of the
dataclass (recursing into dataclass-typed fields), with the field's default and, as its ``--help``,
the field's documentation: the ``Attributes:`` section of the class docstring, or a docstring right
under the field (cleanrl style). The command then receives one argument, ``stages``, the built
dataclass, whose ``__post_init__`` validates the values (a bad one is a `ConfigError`, one
``error:`` line). So ``--help``, the defaults and the validation cannot drift between commands.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import itertools
import re
import textwrap
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

import typer

from skillpoint.errors import SkillpointError


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its one-paragraph documentation (attribute docstrings, then ``Attributes:``)."""
    docs: dict[str, str] = {}
    text = inspect.getdoc(cls) or ""
    match = re.search(r"^Attributes:\n(.*?)(?:\n\S|\Z)", text, re.S | re.M)
    if match:
        current = None
        for line in match.group(1).splitlines():
            head = re.match(r"^\s{4}(\w+)(?: \([^)]*\))?: (.*)$", line)
            if head:
                current = head.group(1)
                docs[current] = head.group(2).strip()
            elif current and line.strip():
                docs[current] += " " + line.strip()
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):  # pragma: no cover - classes defined in a REPL
        return docs
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for node, after in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _cli_type(annotation: Any) -> Any:
    """A type Typer can parse for a field annotation (Literal -> its values' type, X | None kept)."""
    origin = get_origin(annotation)
    if origin is Literal:
        return type(get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        inner = _cli_type(args[0]) if len(args) == 1 else str
        return inner | None
    if annotation is Path or annotation in (int, float, str, bool):
        return annotation
    raise TypeError(f"no command-line form for a field of type {annotation!r}")


def _choices(annotation: Any) -> tuple[Any, ...]:
    origin = get_origin(annotation)
    if origin is Literal:
        return get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        return next((c for a in get_args(annotation) if (c := _choices(a))), ())
    return ()


def _keep(value: Any) -> Any:
    return value


def _path(value: str | None) -> Path | None:
    return None if value is None else Path(value)


def _split(item: type, text: str) -> tuple[Any, ...]:
    return tuple(item(part.strip()) for part in text.split(",") if part.strip())


@dataclasses.dataclass(frozen=True)
class _Option:
    param: str  # the keyword Typer passes
    path: tuple[str, ...]  # field names from the top dataclass down
    convert: Callable[[Any], Any]  # Typer's value -> the field's value


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"field {f.name!r} has no default; it cannot be an optional command-line option")


def _walk(
    cls: type,
    prefix: tuple[str, ...],
    exclude: Sequence[str],
    names: Mapping[str, str],
    defaults: Mapping[str, Any],
    base: Any,
) -> list[tuple[_Option, inspect.Parameter]]:
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.name in exclude or f.name.startswith("_"):
            continue
        hint = hints[f.name]
        default = getattr(base, f.name) if base is not None else _default(f)
        if dataclasses.is_dataclass(hint):
            out += _walk(hint, (*prefix, f.name), exclude, names, defaults, default)
            continue
        default = defaults.get(f.name, default)
        convert: Callable[[Any], Any] = _keep
        if get_origin(hint) is tuple:  # a comma-separated list on the command line
            item = get_args(hint)[0]
            convert = functools.partial(_split, item)
            default, hint = ",".join(map(str, default)), str
        elif Path in (hint, *get_args(hint)):
            convert = _path
            default = None if default is None else str(default)
        flag = names.get(f.name, "--" + f.name.replace("_", "-"))
        help_text = docs.get(f.name, "").replace("``", "")
        help_text = help_text[:1].upper() + help_text[1:]
        choices = _choices(hint)
        if choices and not help_text.startswith(" | ".join(map(str, choices))):
            help_text = f"{help_text} (one of: {', '.join(map(str, choices))})".strip()
        param = "__".join(("", *prefix, f.name))
        kind = _cli_type(hint)
        decls = [flag] if kind is not bool else [f"{flag}/--no-{flag[2:]}"]
        annotation = Annotated[kind, typer.Option(*decls, help=help_text)]  # type: ignore[valid-type]
        out.append(
            (
                _Option(param, (*prefix, f.name), convert),
                inspect.Parameter(
                    param, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation
                ),
            )
        )
    return out


def _build(cls: type, values: Mapping[tuple[str, ...], Any], prefix: tuple[str, ...] = ()) -> Any:
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        path = (*prefix, f.name)
        if dataclasses.is_dataclass(hints[f.name]):
            nested = {k: v for k, v in values.items() if k[: len(path)] == path}
            if nested:
                kwargs[f.name] = _build(hints[f.name], values, path)
        elif path in values:
            kwargs[f.name] = values[path]
    return cls(**kwargs)


def options_from(
    param: str,
    cls: type,
    *,
    exclude: Sequence[str] = (),
    names: Mapping[str, str] | None = None,
    defaults: Mapping[str, Any] | None = None,
    prepare: Callable[[dict[tuple[str, ...], Any]], None] | None = None,
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a Typer command: one option per field of ``cls``; the command gets ``param=cls(...)``.

    Args:
        param: the command's parameter that receives the built dataclass.
        cls: a frozen config dataclass whose fields all have defaults.
        exclude: fields (at any depth) that are not options (they keep their defaults).
        names: field -> option name, where it is not ``--field-name`` (e.g. ``timeout_s`` -> ``--timeout``).
        defaults: field -> the command's default, where it differs from the dataclass's.
        prepare: adjusts the parsed values (field path -> value) before the dataclass is built, e.g. to
            derive an excluded field from a given one.
    """

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        signature = inspect.signature(fn)
        resolved = typing.get_type_hints(fn, include_extras=True)  # the command module's names
        kept = [
            p.replace(annotation=resolved.get(p.name, p.annotation))
            for p in signature.parameters.values()
            if p.name != param
        ]
        options = _walk(cls, (), exclude, names or {}, defaults or {}, None)

        @functools.wraps(fn)
        def command(*args: Any, **kwargs: Any) -> Any:
            values = {}
            for option, _ in options:
                value = kwargs.pop(option.param)
                values[option.path] = option.convert(value)
            if prepare is not None:
                prepare(values)
            kwargs[param] = _build(cls, values)
            return fn(*args, **kwargs)

        params = [*kept, *(p for _, p in options)]
        # Parameters with defaults must follow those without (the command's own required options).
        params.sort(key=lambda p: p.default is not inspect.Parameter.empty)
        params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in params]
        command.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
        command.__annotations__ = {p.name: p.annotation for p in params}
        return command

    return decorate


# --- option aliases the commands share (typer's Annotated options) ----------------------------

OutDir = Annotated[Path, typer.Option("--out", help="Output directory.")]


def known_task(name: str | None) -> str | None:
    """Typer callback: a task variant name, or a usage error listing the valid ones (None passes)."""
    if name is None:
        return None
    from skillpoint.sim.tasks import get_task

    try:
        get_task(name)
    except KeyError as exc:
        raise typer.BadParameter(str(exc.args[0])) from None
    return name


TaskOpt = Annotated[str, typer.Option(help="Task variant (see `skillpoint tasks`).", callback=known_task)]


SkillsOpt = Annotated[
    str, typer.Option(help="scripted | learned:DIR (checkpoints DIR/pick, DIR/insert, DIR/place).")
]
SceneSizeOpt = Annotated[int, typer.Option(help="Scene camera size (the VLM images), pixels.")]


def _known_camera(value: str) -> str:
    """Typer callback: a camera profile `skillpoint.sensor.profile` knows."""
    from skillpoint.sensor import PROFILES

    if value not in PROFILES:
        raise typer.BadParameter(f"unknown camera profile {value!r}; known: {', '.join(PROFILES)}")
    return value


CameraOpt = Annotated[
    str,
    typer.Option(
        help="The simulated scene camera: ideal (exact depth) | d435 | d405 (RealSense-like depth noise, "
        "holes, flying pixels, quantisation, colour noise; docs/SIM.md).",
        callback=_known_camera,
    ),
]


RerunOpt = Annotated[
    Path | None,
    typer.Option(
        help="Also log to a Rerun recording (FILE.rrd for run, a folder of one FILE per episode for "
        "bench execute): images and markers, decisions, targets, the TCP, the policy cameras, the "
        "judges; open with `rerun FILE.rrd` (the rerun extra).",
    ),
]


def _eval_split(value: str) -> str:
    """Typer callback: a split a bench may run on (`skillpoint.seeds`; train is the demonstrations')."""
    if value not in ("dev", "test"):
        raise typer.BadParameter(f"split must be dev or test, got {value!r}")
    return value


SplitOpt = Annotated[
    str,
    typer.Option(
        help="Which seeds (skillpoint.seeds): dev (development, 100000-499999) or test (the sealed "
        "split, 500000-999999, for final tables only; a bench reaches it only when it is named).",
        callback=_eval_split,
    ),
]
CalibErrorOpt = Annotated[
    str | None,
    typer.Option(
        help="MM,DEG: the camera model the loop is given is this far off the one that renders (a "
        "hand-eye calibration's error, its direction drawn per episode), e.g. 2,0.3.",
    ),
]


def _disturb_count(value: int) -> int:
    """Typer callback: a number of disturbances per episode `DisturbSchedule` can give (0-5)."""
    from skillpoint.session import check_disturb

    try:
        check_disturb(value)
    except SkillpointError as exc:
        raise typer.BadParameter(str(exc)) from None
    return value


DisturbOpt = Annotated[
    int,
    typer.Option(
        help="Seeded disturbances between iterations (a seated gear knocked off, a table gear moved): "
        "how many per episode, 0-5 (at most one before each of iterations 2-6); the loop must notice "
        "them from the images and redo the work.",
        callback=_disturb_count,
    ),
]


WorkersOpt = Annotated[
    int, typer.Option(help="Episodes run at once in local worker processes (1 torch thread each).")
]


RayOpt = Annotated[
    str | None,
    typer.Option(
        help="Run on Ray: a cluster ADDRESS, auto (a cluster already running), local (a private one here); "
        "also $RAY_ADDRESS; extra 'ray'."
    ),
]


AddressArg = Annotated[str, typer.Argument(help="The robot server, tcp://HOST:PORT.")]


MoveNoiseOpt = Annotated[
    str | None,
    typer.Option(help="Move-target noise as MM,DEG: +- MM in x and y, +- DEG of yaw (e.g. 20,10)."),
]
StartOpt = Annotated[
    list[str] | None,
    typer.Option(
        help="Start kind, repeatable (pick: handover, seated, tip, beside; insert: handover, "
        "offcentre; place: handover, crowded); 'all': every kind of the skill. Default handover."
    ),
]


def move_noise(noise: str | None, noise_xy: float) -> Any:
    """The `HandoverNoise` of ``--noise MM,DEG``, else of ``--noise-xy`` (a clear error on bad text)."""
    from skillpoint.skills.handover import HandoverNoise

    try:
        return HandoverNoise.parse(noise) if noise is not None else HandoverNoise(xy_m=noise_xy)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--noise") from None


def start_kinds(skill: str, start: list[str] | None) -> tuple[str, ...]:
    """The start kinds of ``--start`` (``all``: every kind of ``skill``), checked against ``skill``."""
    from skillpoint.errors import ConfigError
    from skillpoint.skills.handover import START_KINDS, check_start_kind

    kinds = tuple(start or ["handover"])
    if "all" in kinds:
        kinds = START_KINDS.get(skill, ("handover",))
    try:
        for kind in kinds:
            check_start_kind(skill, kind)
    except ConfigError as exc:
        raise typer.BadParameter(str(exc), param_hint="--start") from None
    return kinds
