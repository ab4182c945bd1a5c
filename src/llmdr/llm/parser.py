"""Parse a model's reply into deadlock groups, or fail loudly with the reply attached.

Accepted: a JSON list of groups, a single group object, or ``{"groups": [...]}``; bare,
in a code fence, or after prose. A group is ``{"agent_id": [ids], "solution": "leader" |
"radiation"}``. Checked: every id is a candidate of the window, no agent is in two groups
(or twice in one), no group is empty, the solution is known. The caller decides whether
to ask again, and then whether to fall back.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Iterator
from typing import Any

from llmdr.detection import DeadlockGroup
from llmdr.llm.errors import ReplyParseError
from llmdr.types import Strategy

FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)
ID_KEYS = ("agent_id", "agent_ids", "agents")


def _standalone(text: str, start: int) -> bool:
    """Whether a value at ``start`` is not an element or member of an enclosing (maybe broken) value."""
    before = text[:start].rstrip()
    if not before:
        return True
    if before[-1] == ":":  # a member ("key": value) or prose ("Answer: [...]")
        return not before[:-1].rstrip().endswith('"')
    return before[-1] not in "[,"


def _json_candidates(text: str) -> Iterator[Any]:
    """JSON values in ``text``: the whole text, each fenced block, then each standalone value at ``[`` or ``{``."""
    decoder = json.JSONDecoder()
    for chunk in (text.strip(), *(m.group(1).strip() for m in FENCE.finditer(text))):
        try:
            yield json.loads(chunk)
        except json.JSONDecodeError:
            pass
    for m in re.finditer(r"[\[{]", text):
        if not _standalone(text, m.start()):
            continue
        try:
            yield decoder.raw_decode(text, m.start())[0]
        except json.JSONDecodeError:
            continue


def _answer_shaped(value: Any) -> bool:
    if isinstance(value, list):
        return all(isinstance(v, dict) for v in value)
    return _is_group(value) or (isinstance(value, dict) and "groups" in value)


def extract_json(text: str) -> Any:
    """The first answer-shaped JSON value in ``text`` (else the first list or object).

    Raises :class:`ReplyParseError` when there is none.
    """
    first: Any = None
    for value in _json_candidates(text):
        if _answer_shaped(value):
            return value
        if first is None and isinstance(value, (list, dict)):
            first = value
    if first is not None:
        return first
    raise ReplyParseError("no complete JSON list or object found in the reply", text)


def _is_group(value: Any) -> bool:
    return isinstance(value, dict) and any(k in value for k in ID_KEYS)


def _group_items(value: Any, reply: str) -> list[Any]:
    if isinstance(value, list):
        return value
    if _is_group(value):
        return [value]
    if isinstance(value, dict) and "groups" in value:
        groups = value["groups"]
        if not isinstance(groups, list):
            raise ReplyParseError(f'"groups" must be a list, got {type(groups).__name__}', reply)
        return groups
    raise ReplyParseError('expected a list of groups, a group object or {"groups": [...]}', reply)


def _ids(item: dict[str, Any], reply: str) -> list[int]:
    raw = next((item[k] for k in ID_KEYS if k in item), None)
    if isinstance(raw, int) and not isinstance(raw, bool):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise ReplyParseError(f'"agent_id" must be a non-empty list of agent IDs, got {raw!r}', reply)
    out = []
    for a in raw:
        if isinstance(a, bool) or not isinstance(a, (int, str)) or not str(a).strip().lstrip("-").isdigit():
            raise ReplyParseError(f"agent ID {a!r} is not an integer", reply)
        out.append(int(a))
    return out


def _strategy(item: dict[str, Any], reply: str) -> Strategy:
    raw = item.get("solution")
    try:
        return Strategy(str(raw).strip().lower())
    except ValueError:
        raise ReplyParseError(f'solution must be "leader" or "radiation", got {raw!r}', reply) from None


def parse_groups(reply: str, candidates: Iterable[int]) -> tuple[DeadlockGroup, ...]:
    """The deadlock groups in ``reply``; raises :class:`ReplyParseError` naming the first problem.

    Args:
        reply: the model's text.
        candidates: the agent ids shown to the model.
    """
    allowed = {int(a) for a in candidates}
    seen: set[int] = set()
    groups = []
    for item in _group_items(extract_json(reply), reply):
        if not isinstance(item, dict):
            raise ReplyParseError(f"each group must be an object, got {item!r}", reply)
        ids = _ids(item, reply)
        unknown = sorted(set(ids) - allowed)
        if unknown:
            raise ReplyParseError(f"agent IDs {unknown} are not among the listed agents", reply)
        twice = sorted({a for a in ids if a in seen or ids.count(a) > 1})
        if twice:
            raise ReplyParseError(f"agent IDs {twice} appear more than once", reply)
        seen.update(ids)
        groups.append(DeadlockGroup(tuple(sorted(ids)), _strategy(item, reply)))
    return tuple(groups)
