"""The solution validator: legal moves, no vertex or swap conflicts, correct reported result.

Every solver and runner test uses :func:`validate_paths`; ``llmdr validate`` runs
:func:`validate_trajectory_file` on a trajectory JSON.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.errors import IllegalMoveError, SwapConflictError, VertexConflictError, WrongResultError
from llmdr.grid import Grid
from llmdr.types import IntArray


def _check_moves(grid: Grid, paths: IntArray) -> None:
    n, t1, _ = paths.shape
    r, c = paths[..., 0], paths[..., 1]
    inside = (r >= 0) & (r < grid.height) & (c >= 0) & (c < grid.width)
    if not inside.all():
        a, t = (int(v) for v in np.argwhere(~inside)[0])
        raise IllegalMoveError(f"agent {a} is off the map at step {t}: {paths[a, t].tolist()}", (a,), t, tuple(paths[a, t].tolist()))
    blocked = grid.obstacles[r, c]
    if blocked.any():
        a, t = (int(v) for v in np.argwhere(blocked)[0])
        raise IllegalMoveError(f"agent {a} is on an obstacle at step {t}: {paths[a, t].tolist()}", (a,), t, tuple(paths[a, t].tolist()))
    jump = np.abs(np.diff(paths, axis=1)).sum(axis=2) > 1
    if jump.any():
        a, t = (int(v) for v in np.argwhere(jump)[0])
        raise IllegalMoveError(
            f"agent {a} jumps from {paths[a, t].tolist()} to {paths[a, t + 1].tolist()} at step {t + 1}",
            (a,), t + 1, tuple(paths[a, t + 1].tolist()),
        )


def _check_conflicts(grid: Grid, paths: IntArray) -> None:
    n, t1, _ = paths.shape
    flat = paths[..., 0] * grid.width + paths[..., 1]  # (N, T+1)
    for t in range(t1):
        cells = flat[:, t]
        uniq, counts = np.unique(cells, return_counts=True)
        if (counts > 1).any():
            cell = int(uniq[counts > 1][0])
            agents = tuple(int(a) for a in np.nonzero(cells == cell)[0])
            rc = divmod(cell, grid.width)
            raise VertexConflictError(f"agents {list(agents)} share cell {list(rc)} at step {t}", agents, t, rc)
        if t == 0:
            continue
        prev = flat[:, t - 1]
        moved = np.nonzero(prev != cells)[0]
        where = {int(prev[a]): int(a) for a in moved}
        for a in moved.tolist():
            b = where.get(int(cells[a]))
            if b is not None and b != a and cells[b] == prev[a]:
                rc = divmod(int(prev[a]), grid.width)
                raise SwapConflictError(f"agents {a} and {b} swap cells at step {t}", (a, b), t, rc)


def validate_paths(
    grid: Grid,
    starts: Any,
    goals: Any,
    paths: Any,
    success: bool | None = None,
    steps: int | None = None,
) -> None:
    """Raise a :class:`~llmdr.errors.SolutionError` subclass if the solution breaks a rule.

    Args:
        grid: the map.
        starts, goals: ``(num_agents, 2)`` cells.
        paths: ``(num_agents, T + 1, 2)`` cell of each agent at steps ``0..T``.
        success: the reported outcome; checked if given (success means every agent is
            on its goal at step ``T`` and at no earlier step).
        steps: the reported episode length; checked against ``T`` if given.
    """
    p = np.asarray(paths, dtype=np.int64)
    s = np.asarray(starts, dtype=np.int64).reshape(-1, 2)
    g = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
    if p.ndim != 3 or p.shape[0] != len(s) or p.shape[2] != 2 or p.shape[1] == 0:
        raise WrongResultError(f"paths must have shape (num_agents={len(s)}, T+1, 2), got {p.shape}")
    bad = np.nonzero((p[:, 0] != s).any(axis=1))[0]
    if bad.size:
        a = int(bad[0])
        raise IllegalMoveError(f"agent {a} starts at {p[a, 0].tolist()}, not at its start {s[a].tolist()}", (a,), 0)
    _check_moves(grid, p)
    _check_conflicts(grid, p)
    all_in = (p == g[:, None, :]).all(axis=2).all(axis=0)  # (T+1,)
    t_last = p.shape[1] - 1
    if steps is not None and steps != t_last:
        raise WrongResultError(f"reported {steps} steps but the paths cover {t_last}", step=t_last)
    if success is None:
        return
    first = int(np.argmax(all_in)) if all_in.any() else None
    if success and first != t_last:
        where = "never" if first is None else f"first at step {first}"
        off = tuple(int(a) for a in np.nonzero((p[:, -1] != g).any(axis=1))[0])
        raise WrongResultError(f"reported success at step {t_last}, but all agents are on their goals {where}", off, t_last)
    if not success and first is not None:
        raise WrongResultError(f"reported failure, but all agents are on their goals at step {first}", step=first)


def validate_trajectory(doc: dict[str, Any]) -> None:
    """Validate a trajectory document (the ``--out`` JSON of ``llmdr run``)."""
    for key in ("grid", "starts", "goals", "paths"):
        if key not in doc:
            raise WrongResultError(f"trajectory has no {key!r}")
    grid = Grid.from_rows(list(doc["grid"]), source="trajectory grid")
    validate_paths(grid, doc["starts"], doc["goals"], doc["paths"], doc.get("success"), doc.get("steps"))


def validate_trajectory_file(path: str | Path) -> dict[str, Any]:
    """Read and validate a trajectory JSON; returns the document."""
    doc: dict[str, Any] = json.loads(Path(path).read_text())
    validate_trajectory(doc)
    return doc
