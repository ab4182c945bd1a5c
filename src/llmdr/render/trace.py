"""Reading the LLM detector's trace (JSONL, one object per model call) for the viewer.

The reader is tolerant: it looks for each field under several names, and a line that
is not a JSON object is skipped and reported (never silently turned into "no call").
Keys looked for, first match wins:

- step: ``step``, ``env_step``, ``timestep``, ``t``, or ``window.step`` / ``window.start``;
- loop: ``loop``, ``detection_loop``;
- prompt: ``prompt`` (a string, or a list of chat messages), ``messages`` (a list of
  ``{"role", "content"}``, where ``content`` is a string or a list of ``{"text": ...}``
  parts), or ``request.messages``;
- reply: ``reply``, ``response``, ``completion``, ``output``, ``answer``, ``raw_reply``,
  ``content``; a reply that is an OpenAI-style object gives ``choices[0].message.content``;
- groups: ``groups``, ``parsed_groups``, ``parsed``, ``detection``: a list of groups, each
  ``{"agent_id": [...]}`` (or ``agents`` / ``ids``) or a plain list of ids, or an object
  holding such a list under ``groups``.

A prompt line mentions agent ``k`` when it contains ``agent k``, ``Agent #k``,
``agent_k``, ``agent_id: k``, ``"agent_id": [k, ...]`` or ``agents k, j and i``
(any case). :func:`mentioned_agents` is that rule.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

STEP_KEYS = ("step", "env_step", "timestep", "t")
LOOP_KEYS = ("loop", "detection_loop")
PROMPT_KEYS = ("prompt", "messages")
REPLY_KEYS = ("reply", "response", "completion", "output", "answer", "raw_reply", "content")
GROUP_KEYS = ("groups", "parsed_groups", "parsed", "detection")
GROUP_ID_KEYS = ("agent_id", "agent_ids", "agents", "ids")

_MENTION = re.compile(
    r"\bagents?(?:[ _-]?ids?)?[\s#:=\"'\[(_-]*(\d+(?:\s*(?:,|and|&)\s*\d+)*)",
    re.IGNORECASE,
)


@dataclass(frozen=True)
class TraceCall:
    """One model call of the trace.

    Attributes:
        line: its 1-based line number in the file.
        step: the environment step of the detection, if recorded.
        loop: the detection loop, if recorded.
        prompt_lines: the prompt, split into lines (chat messages joined, each headed by its role).
        reply: the model's answer as text.
        groups: agent ids of each parsed group.
        mentions: agent id -> indices into ``prompt_lines`` of the lines mentioning it.
    """

    line: int
    step: int | None
    loop: int | None
    prompt_lines: tuple[str, ...]
    reply: str
    groups: tuple[tuple[int, ...], ...]
    mentions: dict[int, tuple[int, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class Trace:
    """A read trace: the calls, and the lines that could not be read (line number, reason)."""

    calls: tuple[TraceCall, ...]
    skipped: tuple[tuple[int, str], ...] = ()


def mentioned_agents(line: str) -> set[int]:
    """The agent ids a prompt line mentions (see the module docstring for the forms)."""
    ids: set[int] = set()
    for match in _MENTION.finditer(line):
        ids.update(int(x) for x in re.findall(r"\d+", match.group(1)))
    return ids


def read_trace(path: str | Path) -> Trace:
    """Read a JSONL trace file; unreadable lines are skipped and listed in ``Trace.skipped``."""
    calls, skipped = [], []
    for number, raw in enumerate(Path(path).read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
        except json.JSONDecodeError as exc:
            skipped.append((number, f"not JSON: {exc.msg}"))
            continue
        if not isinstance(obj, dict):
            skipped.append((number, f"expected an object, got {type(obj).__name__}"))
            continue
        calls.append(trace_call(obj, number))
    return Trace(tuple(calls), tuple(skipped))


def trace_call(obj: dict[str, Any], line: int = 0) -> TraceCall:
    """One trace record, read with the tolerant key rules."""
    prompt = prompt_text(obj)
    lines = tuple(prompt.splitlines())
    mentions: dict[int, list[int]] = {}
    for i, text in enumerate(lines):
        for agent in mentioned_agents(text):
            mentions.setdefault(agent, []).append(i)
    return TraceCall(
        line=line,
        step=_int(_first(obj, STEP_KEYS, _nested(obj, "window", ("step", "start")))),
        loop=_int(_first(obj, LOOP_KEYS)),
        prompt_lines=lines,
        reply=reply_text(obj),
        groups=parse_groups(_first(obj, GROUP_KEYS)),
        mentions={a: tuple(v) for a, v in sorted(mentions.items())},
    )


def prompt_text(obj: dict[str, Any]) -> str:
    """The prompt as text; chat messages are joined, each headed ``[role]``."""
    value = _first(obj, PROMPT_KEYS, _nested(obj, "request", ("messages", "prompt")))
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return "\n".join(_message_text(m) for m in value)
    return "" if value is None else json.dumps(value)


def _message_text(message: Any) -> str:
    if not isinstance(message, dict):
        return str(message)
    content = message.get("content", "")
    if isinstance(content, list):
        content = "\n".join(str(p.get("text", "")) if isinstance(p, dict) else str(p) for p in content)
    role = message.get("role")
    return f"[{role}]\n{content}" if role else str(content)


def reply_text(obj: dict[str, Any]) -> str:
    """The model's answer as text."""
    value = _first(obj, REPLY_KEYS)
    if isinstance(value, dict):
        try:
            value = value["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            return json.dumps(value)
    if value is None:
        return ""
    return value if isinstance(value, str) else json.dumps(value)


def parse_groups(value: Any) -> tuple[tuple[int, ...], ...]:
    """Groups of agent ids from any of the accepted shapes; anything else gives no groups."""
    if isinstance(value, dict):
        value = value.get("groups", [value] if any(k in value for k in GROUP_ID_KEYS) else [])
    if not isinstance(value, list):
        return ()
    groups = []
    for group in value:
        ids = _first(group, GROUP_ID_KEYS) if isinstance(group, dict) else group
        if isinstance(ids, list):
            groups.append(tuple(int(a) for a in ids if _int(a) is not None))
    return tuple(groups)


def _first(obj: Any, keys: tuple[str, ...], default: Any = None) -> Any:
    if isinstance(obj, dict):
        for key in keys:
            if obj.get(key) is not None:
                return obj[key]
    return default


def _nested(obj: dict[str, Any], outer: str, keys: tuple[str, ...]) -> Any:
    return _first(obj.get(outer), keys)


def _int(value: Any) -> int | None:
    if isinstance(value, bool):
        return None
    try:
        return int(value)
    except (TypeError, ValueError):
        return None
