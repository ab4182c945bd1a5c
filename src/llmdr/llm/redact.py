"""Keep secrets out of every text llmdr writes: traces, logs, caches, errors, results."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

MASK = "***"
MIN_SECRET_LENGTH = 4  # shorter strings would mask ordinary text


def redact(text: str, secrets: Iterable[str]) -> str:
    """``text`` with every occurrence of each secret replaced by ``***``."""
    for secret in secrets:
        if len(secret) >= MIN_SECRET_LENGTH:
            text = text.replace(secret, MASK)
    return text


def redact_obj(value: Any, secrets: Iterable[str]) -> Any:
    """A copy of a JSON-like value (dicts, lists, strings) with secrets masked in every string."""
    keys = tuple(secrets)
    if isinstance(value, str):
        return redact(value, keys)
    if isinstance(value, dict):
        return {redact(str(k), keys): redact_obj(v, keys) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [redact_obj(v, keys) for v in value]
    return value
