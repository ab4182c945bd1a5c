"""The one spec grammar: ``kind``, ``kind:ARG`` and ``KEY=VALUE,...`` options.

Policies, detectors and methods are named by short specs on the command line, in bench
configs and in result files: ``greedy:noise=0.1,seed=3``, ``onnx:model.onnx``,
``llm:model=gpt-4o,gate=rules``. This module only parses and writes that text; what a
kind means is up to :mod:`llmdr.registry`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from llmdr.errors import LlmdrError


class SpecError(LlmdrError, ValueError):
    """A spec string is malformed; the message quotes the offending part."""


def split_spec(spec: str) -> tuple[str, str]:
    """``"kind:ARG"`` -> ``("kind", "ARG")``; ``"kind"`` -> ``("kind", "")``."""
    kind, _, arg = spec.partition(":")
    return kind.strip(), arg


def parse_value(text: str) -> Any:
    """An option value: an int or a float when it reads as one, else the text."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            continue
    return text


def parse_options(text: str) -> dict[str, Any]:
    """``a=1,b=x`` -> ``{"a": 1, "b": "x"}`` (ints and floats converted).

    Raises:
        SpecError: a part is not ``key=value`` or a key is given twice.
    """
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        if "=" not in part:
            raise SpecError(f"expected key=value, got {part!r}")
        key, value = (s.strip() for s in part.split("=", 1))
        if not key:
            raise SpecError(f"empty key in {part!r}")
        if key in out:
            raise SpecError(f"{key!r} is given twice in {text!r}")
        out[key] = parse_value(value)
    return out


def format_options(options: Mapping[str, Any]) -> str:
    """The inverse of :func:`parse_options`: ``{"a": 1, "b": True}`` -> ``a=1,b=true``."""
    return ",".join(f"{k}={_text(v)}" for k, v in options.items() if v is not None)


def format_spec(kind: str, options: Mapping[str, Any]) -> str:
    """``kind`` or ``kind:KEY=VALUE,...``."""
    text = format_options(options)
    return f"{kind}:{text}" if text else kind


def _text(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)
