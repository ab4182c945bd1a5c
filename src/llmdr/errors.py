"""Typed errors raised by llmdr. Each message names the file, line, agent or cell at fault."""

from __future__ import annotations


class LlmdrError(Exception):
    """Base class of every error llmdr raises on purpose."""


class MapFormatError(LlmdrError, ValueError):
    """A map file or grid is malformed (unknown character, wrong size, missing header)."""


class InstanceError(LlmdrError, ValueError):
    """An instance is invalid: bad start or goal, duplicates, unreachable goal."""


class SolutionError(LlmdrError):
    """A solution breaks a rule. ``agents``, ``step`` and ``cell`` say where."""

    def __init__(
        self,
        message: str,
        agents: tuple[int, ...] = (),
        step: int | None = None,
        cell: tuple[int, int] | None = None,
    ) -> None:
        super().__init__(message)
        self.agents = agents
        self.step = step
        self.cell = cell


class IllegalMoveError(SolutionError):
    """An agent jumped more than one cell, left the map or entered an obstacle."""


class VertexConflictError(SolutionError):
    """Two agents occupy the same cell at the same step."""


class SwapConflictError(SolutionError):
    """Two agents swap cells along one edge in one step."""


class WrongResultError(SolutionError):
    """The reported success, step count or a ``result`` metric does not match the paths."""


class TrajectoryFormatError(SolutionError, ValueError):
    """A trajectory document is malformed: wrong format string, a missing or null field, a
    wrong type, ragged or mismatched lists. The message starts with the field at fault."""


class PolicyError(LlmdrError):
    """A policy cannot be loaded or returned an invalid output (wrong shape, NaN)."""
