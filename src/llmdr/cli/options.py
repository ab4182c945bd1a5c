"""Options grouped into the objects they build: one frozen dataclass per group.

A command takes one instance of each group, e.g. ``run(instance: InstanceOptions,
loop: LoopOptions, ...)``; :func:`grouped` shows typer the groups' fields as the command's
own options (each field is ``Annotated[type, typer.Option(...)] = default``) and hands the
parsed values back to the command regrouped into the dataclass instances. A group's
``PANEL`` names the section of ``--help`` its options are listed under.
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from collections.abc import Callable
from copy import copy
from typing import Any, TypeVar

from typer.models import OptionInfo

F = TypeVar("F", bound=Callable[..., Any])


def option_fields(group: type) -> list[inspect.Parameter]:
    """The fields of a dataclass ``group`` as keyword-only parameters typer can read.

    Args:
        group: a dataclass whose fields are ``Annotated[type, typer.Option(...)]`` with defaults.

    Returns:
        One parameter per field, its annotation resolved, in the ``group.PANEL`` help section
        when the option names none.

    Raises:
        TypeError: ``group`` is not a dataclass, or a field has no default or no ``typer.Option``.
    """
    if not dataclasses.is_dataclass(group):
        raise TypeError(f"{group!r} is not a dataclass")
    hints = typing.get_type_hints(group, include_extras=True)
    panel = getattr(group, "PANEL", None)
    params = []
    for f in dataclasses.fields(group):
        if f.default is dataclasses.MISSING:
            raise TypeError(f"{group.__name__}.{f.name} needs a default")
        hint = hints[f.name]
        info = option_info(hint, f"{group.__name__}.{f.name}")
        if panel and info.rich_help_panel is None:
            info = copy(info)
            info.rich_help_panel = panel
            hint = typing.Annotated[typing.get_args(hint)[0], info]
        params.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=hint))
    return params


def option_info(hint: Any, where: str) -> OptionInfo:
    """The ``typer.Option`` of an ``Annotated`` hint (``TypeError`` naming ``where`` if none)."""
    found = [a for a in getattr(hint, "__metadata__", ()) if isinstance(a, OptionInfo)]
    if len(found) != 1:
        raise TypeError(f"{where} must be Annotated[..., typer.Option(...)]")
    return found[0]


def flag(group: type, name: str) -> str:
    """The command-line flag of field ``name`` of ``group``, e.g. ``--map`` or ``--cache``."""
    info = option_info(typing.get_type_hints(group, include_extras=True)[name], f"{group.__name__}.{name}")
    decls = [d for d in (info.default if isinstance(info.default, str) else None, *(info.param_decls or ()))
             if isinstance(d, str)]
    first = decls[0] if decls else "--" + name.replace("_", "-")
    return first.split("/")[0]


def grouped(command: F) -> F:
    """Flatten a command's dataclass-typed parameters into typer options, regroup them on call.

    Args:
        command: a function whose parameters are annotated with option-group dataclasses
            (and possibly ordinary typer parameters, kept as they are).

    Returns:
        A function with the flattened signature that typer registers; calling it builds one
        instance of each group from the parsed values and calls ``command`` with them.

    Raises:
        TypeError: two options share a name, or a group is malformed (see :func:`option_fields`).
    """
    flat = flattened(command, command)
    flat.grouped_command = command  # type: ignore[attr-defined]
    return typing.cast(F, flat)


def flattened(command: Callable[..., Any], call: Callable[..., Any]) -> Callable[..., Any]:
    """A function with ``command``'s groups flattened (see :func:`grouped`) that regroups and calls ``call``."""
    hints = typing.get_type_hints(command, include_extras=True)
    groups: dict[str, type] = {}
    params: list[inspect.Parameter] = []
    for p in inspect.signature(command).parameters.values():
        hint = hints.get(p.name, p.annotation)
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            groups[p.name] = hint
            params += option_fields(hint)
        else:
            params.append(p.replace(annotation=hint, kind=inspect.Parameter.KEYWORD_ONLY))
    names = [p.name for p in params]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise TypeError(f"{command.__name__}: options {twice} are declared twice")

    def wrapper(**values: Any) -> Any:
        built = {name: cls(**{f.name: values.pop(f.name) for f in dataclasses.fields(cls)})
                 for name, cls in groups.items()}
        return call(**built, **values)

    wrapper.__name__, wrapper.__doc__ = command.__name__, command.__doc__
    wrapper.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    wrapper.__annotations__ = {p.name: p.annotation for p in params}
    return wrapper
