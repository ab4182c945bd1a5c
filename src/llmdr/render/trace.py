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
- groups: ``groups``, the detector's answer as written by the LLM detector (a list of
  ``{"agent_id": [...], "solution": ...}``, read with :func:`llmdr.events.group_from_json`).

A prompt line is *about* agent ``k`` when it starts with ``Agent k`` (also ``agent_k``,
``Agent #k``, ``{"agent_id": k``; any case): the window's row of that agent
(:func:`line_subject`). A line otherwise *mentions* ``k`` when it contains ``agent k``,
``agent_id: k``, ``"agent_id": [k, ...]``, ``agents k, j and i`` or lists ``k`` after
``near:`` (:func:`mentioned_agents`). The viewer shows the lines about an agent, and
the other lines that mention it (which may include the prompt's examples) folded away.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llmdr.events import EventFormatError, group_from_json
from llmdr.tracefile import read_jsonl

STEP_KEYS = ("step", "env_step", "timestep", "t")
LOOP_KEYS = ("loop", "detection_loop")
PROMPT_KEYS = ("prompt", "messages")
REPLY_KEYS = ("reply", "response", "completion", "output", "answer", "raw_reply", "content")

_MENTION = re.compile(
    r"\bagents?(?:[ _-]?ids?)?[\s#:=\"'\[(_-]*(\d+(?:\s*(?:,|and|&)\s*\d+)*)",
    re.IGNORECASE,
)
_SUBJECT = re.compile(r"^\s*[{\[]?\s*[\"']?agent(?:[ _-]?id)?[\"']?[\s#:=_-]*(\d+)\b", re.IGNORECASE)
_NEAR = re.compile(r"\bnear\s*:\s*([^;.\n]*)", re.IGNORECASE)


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
        about: agent id -> indices into ``prompt_lines`` of the lines about it.
        mentions: agent id -> indices of the other lines that mention it.
    """

    line: int
    step: int | None
    loop: int | None
    prompt_lines: tuple[str, ...]
    reply: str
    groups: tuple[tuple[int, ...], ...]
    about: dict[int, tuple[int, ...]] = field(default_factory=dict)
    mentions: dict[int, tuple[int, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class Trace:
    """A read trace: the calls, and the lines that could not be read (line number, reason)."""

    calls: tuple[TraceCall, ...]
    skipped: tuple[tuple[int, str], ...] = ()


def line_subject(line: str) -> int | None:
    """The agent a prompt line is about (it starts with ``Agent k``), or ``None``."""
    match = _SUBJECT.match(line)
    return int(match.group(1)) if match else None


def mentioned_agents(line: str) -> set[int]:
    """Every agent id a prompt line mentions, its subject included (forms: module docstring)."""
    ids: set[int] = set()
    for match in _MENTION.finditer(line):
        ids.update(int(x) for x in re.findall(r"\d+", match.group(1)))
    for match in _NEAR.finditer(line):
        ids.update(int(x) for x in re.findall(r"(\d+)\s*(?:\(|,|$)", match.group(1)))
    subject = line_subject(line)
    if subject is not None:
        ids.add(subject)
    return ids


def read_trace(path: str | Path) -> Trace:
    """Read a JSONL trace file; unreadable lines are skipped and listed in ``Trace.skipped``."""
    read = read_jsonl(path)
    return Trace(tuple(trace_call(obj, number) for number, obj in read.records), read.skipped)


def trace_call(obj: dict[str, Any], line: int = 0) -> TraceCall:
    """One trace record, read with the tolerant key rules."""
    prompt = prompt_text(obj)
    lines = tuple(prompt.splitlines())
    about, mentions = _line_index(lines)
    return TraceCall(
        line=line,
        step=_int(_first(obj, STEP_KEYS, _nested(obj, "window", ("step", "start")))),
        loop=_int(_first(obj, LOOP_KEYS)),
        prompt_lines=lines,
        reply=reply_text(obj),
        groups=parse_groups(obj.get("groups")),
        about=about,
        mentions=mentions,
    )


def _line_index(lines: tuple[str, ...]) -> tuple[dict[int, tuple[int, ...]], dict[int, tuple[int, ...]]]:
    """Per agent, the lines about it and the other lines that mention it."""
    about: dict[int, list[int]] = {}
    mentions: dict[int, list[int]] = {}
    for i, text in enumerate(lines):
        subject = line_subject(text)
        if subject is not None:
            about.setdefault(subject, []).append(i)
        for agent in mentioned_agents(text) - {subject}:
            mentions.setdefault(agent, []).append(i)
    return ({a: tuple(v) for a, v in sorted(about.items())}, {a: tuple(v) for a, v in sorted(mentions.items())})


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
    """Agent ids of each group of a trace record's ``groups`` (the detector's answer, as
    :meth:`DeadlockGroup.to_json` writes it); anything else gives no groups."""
    if not isinstance(value, list):
        return ()
    try:
        return tuple(group_from_json(g).agent_ids for g in value)
    except EventFormatError:
        return ()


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
