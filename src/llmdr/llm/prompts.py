"""Prompt templates for LLM deadlock detection, and their rendering from a detection window.

Two prompts, each named and versioned by a hash of all its template text:

* ``paper``: Prompt 1 of the paper in full: the three steps, the rules, the raw action
  log (one line per agent: id, goal, ``(Position: [r, c], Arrived|Not arrived)`` per step)
  and the answer format with examples.
* ``digest``: the same decision, but the window is stated as facts computed by code
  (:mod:`llmdr.llm.facts`): cells, moves, revisits, distance to goal at each step, the
  agents within distance 2. Small local models can then do the grouping and strategy.

Every text a model sees is a :class:`string.Template` in this module (``$name`` fields,
so the JSON braces need no escaping). With ``json_mode`` the answer is asked for as an
object ``{"groups": [...]}``, since ``response_format`` JSON requires an object; without
it, as the paper's bare list.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from string import Template

from llmdr.detection import FAR_GOAL, GROUP_DISTANCE, DetectionWindow
from llmdr.llm.facts import AgentFacts, window_facts
from llmdr.llm.types import Message
from llmdr.types import Coord

SYSTEM = Template(
    "You are the manager of a multi-agent path-finding (MAPF) problem. Agents move on a grid "
    "one cell per step (up, down, left, right, or stay) toward their own goal cells. You detect "
    "deadlocks from the agents' behaviour and choose how to resolve each one. You answer with JSON only."
)

PAPER_USER = Template("""You are given $n_actions action logs of agents to detect deadlocks.

Follow these steps in order:

1. Classify deadlocks:
- Detect agents that are exhibiting deadlock conditions.
- Deadlock conditions:
  - No movement: the agent stays in the same cell for the whole window while "Not arrived".
  - Wandering: the agent returns to a cell it had already visited while "Not arrived".
- Not deadlocks:
  - Always "Arrived".
  - Arrived and stationary.
  - Consistent movement: the agent keeps moving without revisiting any cell.

2. Group deadlocked agents:
- Group deadlocked agents that are within a $group_distance-Manhattan distance of each other.
- If a deadlocked agent is within a $group_distance-Manhattan distance of an already arrived agent, include the arrived agent in the same group.

3. Provide solutions:
- Use the "leader" method for independently deadlocked agents (a group of one) or when any agent in the group has a goal more than $far_goal Manhattan units away.
- Use the "radiation" method when all agents in the group are near their goals ($far_goal units or less) and likely to experience repeated deadlocks.

Rules:
- If no agent is deadlocked, answer with no groups.
- No agent may appear in more than one group.
- No trivial groups: every group holds at least one deadlocked agent; never a group of arrived agents only.
- Use only the agent IDs listed below.

Below are the $n_actions action logs of agents. Positions are [row, column]; step 0 is the current position.

$window

$answer_format""")

PAPER_AGENT = Template("Agent $agent_id, Goal: $goal, $steps")
PAPER_STEP = Template("Step $step (Position: $cell, $status)")

DIGEST_USER = Template("""You are given facts about $n_agents agents over their next $n_actions actions, computed from their action logs, to detect deadlocks.

Follow these steps in order:

1. Classify deadlocks. An agent is deadlocked when it is "not arrived" at the last step and at least one of these holds:
- no progress: its distance to goal at the last step is not smaller than at step 0 (this includes not moving at all);
- wandering: it revisited a cell.
Every other agent is not deadlocked (arrived at the last step, or made progress without revisiting a cell).

2. Group deadlocked agents:
- Two deadlocked agents are in the same group when one is in the other's "near" list; groups join up through shared members.
- Then add each agent that is "arrived" at the last step and in the "near" list of a group member to that group (to one group only).

3. Provide solutions:
- "leader" when the group has a single agent, or when any member's goal gap is more than $far_goal.
- "radiation" otherwise (every member's goal gap is $far_goal or less).

Rules:
- If no agent is deadlocked, answer with no groups.
- No agent may appear in more than one group.
- No trivial groups: every group holds at least one deadlocked agent.
- Use only the agent IDs listed below.

Positions are [row, column]. "near" lists the agents within Manhattan distance $group_distance at the last step. "goal gap" is the Manhattan distance from the last cell to the goal.

$window

$answer_format""")

DIGEST_AGENT = Template(
    "Agent $agent_id: goal $goal; cells $cells; moves $moves of $n_actions; distinct cells $distinct; "
    "revisited a cell: $revisited; distance to goal by step: $distances ($progress); "
    "last step: $status, goal gap $goal_gap; near: $near."
)
DIGEST_NEAR = Template("$agent_id ($status)")

LIST_FORMAT = Template("""Provide the agent group status as a JSON list, one object per group, in this format:
[{"agent_id": [Agent IDs in the same group], "solution": "leader" or "radiation"}]

Examples:
- Agents 3 and 7 not moving side by side, one goal more than $far_goal away: [{"agent_id": [3, 7], "solution": "leader"}]
- Agent 2 wandering next to arrived agent 5, both near their goals, and agent 9 stuck alone: [{"agent_id": [2, 5], "solution": "radiation"}, {"agent_id": [9], "solution": "leader"}]
- No deadlock: []

Answer with the JSON only.""")

OBJECT_FORMAT = Template("""Provide the agent group status as a JSON object with a list "groups", one object per group, in this format:
{"groups": [{"agent_id": [Agent IDs in the same group], "solution": "leader" or "radiation"}]}

Examples:
- Agents 3 and 7 not moving side by side, one goal more than $far_goal away: {"groups": [{"agent_id": [3, 7], "solution": "leader"}]}
- Agent 2 wandering next to arrived agent 5, both near their goals, and agent 9 stuck alone: {"groups": [{"agent_id": [2, 5], "solution": "radiation"}, {"agent_id": [9], "solution": "leader"}]}
- No deadlock: {"groups": []}

Answer with the JSON only.""")

REPAIR = Template("""Your answer could not be used: $error.
Answer again in the format asked for: only agent IDs from the list, each at most once, every group non-empty, solution "leader" or "radiation". Answer with the JSON only.""")


@dataclass(frozen=True)
class PromptTemplate:
    """A named prompt: its user template, the templates of one agent's lines, and the function
    that writes the window with them."""

    name: str
    user: Template
    agent_lines: tuple[Template, ...]
    window_text: Callable[[DetectionWindow], str]

    @property
    def hash(self) -> str:
        """8 hex digits of a sha256 over every template text this prompt uses."""
        parts = [self.name, SYSTEM.template, self.user.template, LIST_FORMAT.template, OBJECT_FORMAT.template,
                 REPAIR.template, *(t.template for t in self.agent_lines)]
        return hashlib.sha256("\x00".join(parts).encode()).hexdigest()[:8]

    @property
    def version(self) -> str:
        """``name@hash``, recorded in every result."""
        return f"{self.name}@{self.hash}"


def _cell(cell: Coord | Sequence[int]) -> str:
    return f"[{int(cell[0])}, {int(cell[1])}]"


def _status(arrived: bool, capital: bool) -> str:
    text = "arrived" if arrived else "not arrived"
    return text.capitalize() if capital else text


def paper_window(window: DetectionWindow) -> str:
    """The raw action log: one line per agent with its goal and every step's position and status."""
    lines = []
    for i in range(window.num_candidates):
        steps = ", ".join(
            PAPER_STEP.substitute(step=t, cell=_cell(window.positions[i, t]), status=_status(bool(window.arrived[i, t]), True))
            for t in range(window.positions.shape[1])
        )
        lines.append(PAPER_AGENT.substitute(agent_id=int(window.agent_ids[i]), goal=_cell(window.goals[i]), steps=steps))
    return "\n".join(lines)


def digest_line(f: AgentFacts, n_actions: int) -> str:
    """One agent's facts as a line of the ``digest`` prompt."""
    trend = f"{f.distances[0]} -> {f.distances[-1]}"
    progress = "at goal" if f.arrived[-1] else (f"progress {trend}" if f.progressed else f"no progress {trend}")
    near = ", ".join(DIGEST_NEAR.substitute(agent_id=a, status=_status(arr, False)) for a, arr in f.near) or "none"
    return DIGEST_AGENT.substitute(
        agent_id=f.agent_id, goal=_cell(f.goal), cells=" -> ".join(_cell(c) for c in f.cells), moves=f.moves,
        n_actions=n_actions, distinct=f.distinct_cells, revisited="yes" if f.revisited else "no",
        distances=", ".join(str(d) for d in f.distances), progress=progress, status=_status(f.arrived[-1], False),
        goal_gap=f.goal_gap, near=near,
    )


def digest_window(window: DetectionWindow) -> str:
    """The window as one line of facts per agent."""
    return "\n".join(digest_line(f, window.length) for f in window_facts(window))


PAPER = PromptTemplate("paper", PAPER_USER, (PAPER_AGENT, PAPER_STEP), paper_window)
DIGEST = PromptTemplate("digest", DIGEST_USER, (DIGEST_AGENT, DIGEST_NEAR), digest_window)
PROMPTS = {p.name: p for p in (PAPER, DIGEST)}


def get_prompt(name: str) -> PromptTemplate:
    """The prompt called ``name``; ``ValueError`` naming the known ones otherwise."""
    if name not in PROMPTS:
        raise ValueError(f"unknown prompt {name!r}; known: {', '.join(sorted(PROMPTS))}")
    return PROMPTS[name]


def render(prompt: PromptTemplate, window: DetectionWindow, json_mode: bool) -> list[Message]:
    """The system and user messages asking ``prompt`` about ``window``."""
    fields = {"far_goal": FAR_GOAL, "group_distance": GROUP_DISTANCE}
    answer = (OBJECT_FORMAT if json_mode else LIST_FORMAT).substitute(fields)
    user = prompt.user.substitute(
        fields, n_actions=window.length, n_agents=window.num_candidates, window=prompt.window_text(window), answer_format=answer
    )
    return [{"role": "system", "content": SYSTEM.substitute()}, {"role": "user", "content": user}]


def repair_messages(messages: Sequence[Message], reply: str, error: str) -> list[Message]:
    """The conversation so far, the rejected reply, and a request to answer again stating ``error``."""
    return [*messages, {"role": "assistant", "content": reply}, {"role": "user", "content": REPAIR.substitute(error=error)}]
