"""Shared types: the ``(row, col)`` coordinate alias and the one ``Action`` enum.

Every module of llmdr uses these. Coordinates are always ``(row, col)``; MovingAI's
``(x, y)`` is converted at the file boundary only (see :mod:`llmdr.grid`).
"""

from __future__ import annotations

from enum import Enum, IntEnum

import numpy as np
import numpy.typing as npt

Coord = tuple[int, int]  # (row, col)
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]


class Action(IntEnum):
    """The five actions, in the order used by every policy output: ``(num_agents, 5)``."""

    STAY = 0
    UP = 1
    DOWN = 2
    LEFT = 3
    RIGHT = 4


NUM_ACTIONS = len(Action)

# (5, 2) row/col displacement of each action, indexed by ``Action``.
ACTION_DELTAS: IntArray = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)


class Strategy(str, Enum):
    """A deadlock group's resolution strategy (Section IV of the paper)."""

    LEADER = "leader"
    RADIATION = "radiation"


class Role(str, Enum):
    """An agent's role during a resolution window, in descending priority."""

    LEAD = "lead"
    RADIATE = "radiate"
    FREE = "free"
    YIELD = "yield"
    PLANNED = "planned"  # follows a local joint plan (recurring knots; see llmdr.joint)


DECIDERS = ("policy", "lead", "radiate", "yield", "planned", "solver")
"""Who decided an agent's move at a step (index = the code a :class:`~llmdr.recording.Recorder`
stores): the base policy (also free agents during a resolution and a shielded policy), a
strategized-PIBT role, a planned move (joint search, LaCAM), or a search method with no policy."""
DECIDER_CODE = {name: i for i, name in enumerate(DECIDERS)}
ROLE_DECIDER = {Role.LEAD: "lead", Role.RADIATE: "radiate", Role.FREE: "policy", Role.YIELD: "yield", Role.PLANNED: "planned"}
