"""Detection events: what the LLMDR loop records at each resolution, and reading it back.

An :class:`Event` is written by the runner into the trajectory file (``events``) and read
back by the renderers and the validator through :meth:`Event.from_json`, so the format is
defined once.

JSON form::

    {"step": int, "loop": int, "candidates": [ids], "groups": [{"agent_id": [ids],
     "solution": "leader" | "radiation"}], "roles": {"id": "lead|radiate|yield|planned"},
     "decided_by": "rules|llm|...", "resolved_steps": int, "info": {...}}
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from llmdr.detection import DeadlockGroup
from llmdr.errors import LlmdrError
from llmdr.types import Role, Strategy


class EventFormatError(LlmdrError, ValueError):
    """A recorded event is malformed; the message names the event and the field."""


@dataclass(frozen=True)
class Event:
    """One resolution of the LLMDR loop.

    Attributes:
        step: environment step at which the resolution started.
        loop: the detection loop (1-based) that found the deadlock.
        candidates: ids of the agents in the detection window.
        groups: the deadlock groups with their strategies.
        roles: agent id -> role at the resolution's first step (agents not listed are free).
        decided_by: who detected the deadlock (``rules``, ``llm``, ``llm-fallback``, ...).
        resolved_steps: strategized steps executed for this resolution.
        info: the detector's extra facts (tokens, latency, ...).
    """

    step: int
    loop: int
    candidates: tuple[int, ...]
    groups: tuple[DeadlockGroup, ...]
    roles: Mapping[int, Role] = field(default_factory=dict)
    decided_by: str = "rules"
    resolved_steps: int = 0
    info: Mapping[str, Any] = field(default_factory=dict)

    def agents(self) -> tuple[int, ...]:
        """Every agent of every group, sorted, each once."""
        return tuple(sorted({a for g in self.groups for a in g.agent_ids}))

    def to_json(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "loop": self.loop,
            "candidates": list(self.candidates),
            "groups": [g.to_json() for g in self.groups],
            "roles": {str(a): r.value for a, r in sorted(self.roles.items())},
            "decided_by": self.decided_by,
            "resolved_steps": self.resolved_steps,
            "info": dict(self.info),
        }

    @classmethod
    def from_json(cls, doc: Any, index: int = 0) -> Event:
        """The event of a JSON object; raises :class:`EventFormatError` naming ``events[index].FIELD``."""
        where = f"events[{index}]"
        if not isinstance(doc, dict):
            raise EventFormatError(f"{where}: expected an object, got {type(doc).__name__}")
        groups = doc.get("groups", [])
        if not isinstance(groups, list):
            raise EventFormatError(f"{where}.groups: expected a list, got {type(groups).__name__}")
        return cls(
            step=_int(doc.get("step"), f"{where}.step"),
            loop=_int(doc.get("loop", index + 1), f"{where}.loop"),
            candidates=tuple(_int(a, f"{where}.candidates") for a in _list(doc.get("candidates", []), f"{where}.candidates")),
            groups=tuple(group_from_json(g, f"{where}.groups[{i}]") for i, g in enumerate(groups)),
            roles=_roles(doc.get("roles") or {}, f"{where}.roles"),
            decided_by=str(doc.get("decided_by", "")),
            resolved_steps=_int(doc.get("resolved_steps", 0), f"{where}.resolved_steps"),
            info=dict(doc.get("info") or {}),
        )


def group_from_json(doc: Any, where: str = "group") -> DeadlockGroup:
    """A :class:`DeadlockGroup` from ``{"agent_id": [ids], "solution": ...}`` as written by ``to_json``."""
    if not isinstance(doc, dict):
        raise EventFormatError(f"{where}: expected an object, got {type(doc).__name__}")
    ids = tuple(_int(a, f"{where}.agent_id") for a in _list(doc.get("agent_id"), f"{where}.agent_id"))
    try:
        strategy = Strategy(doc.get("solution"))
    except ValueError:
        raise EventFormatError(f"{where}.solution: expected leader or radiation, got {doc.get('solution')!r}") from None
    return DeadlockGroup(ids, strategy)


def _list(value: Any, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise EventFormatError(f"{where}: expected a list, got {type(value).__name__}")
    return value


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise EventFormatError(f"{where}: expected an integer, got {value!r}")
    return value


def _roles(value: Any, where: str) -> dict[int, Role]:
    if not isinstance(value, dict):
        raise EventFormatError(f"{where}: expected an object, got {type(value).__name__}")
    out: dict[int, Role] = {}
    for key, role in value.items():
        try:
            out[int(key)] = Role(role)
        except ValueError:
            raise EventFormatError(f"{where}.{key}: unknown role {role!r}") from None
    return out
