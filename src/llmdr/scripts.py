"""Scripts: the moves a resolution fixed for some agents, step by step, as one array.

A resolution's planners (the joint search, LaCAM on a knot, LaCAM for every agent) fix the next
cells of the agents they plan. :class:`Scripts` keeps them as columns of a ``(T, k)`` array of flat
cells, one column per scripted agent, a row per step from the resolution's start: every script
advances one row per step, and an agent whose script has ended is free again. The agents keep the
order they were scripted in (the PIBT step plans fixed agents in that order), and every operation
is a vector operation over the scripted agents, so a plan of a whole fleet costs a few array
operations per step.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from llmdr.types import BoolArray, IntArray

_NO_CELLS = np.zeros(0, dtype=np.int64)  # the next cells of no script
_NO_CELLS.setflags(write=False)


class Scripts:
    """The scripted agents' cells for the coming steps (see the module docstring).

    Args:
        num_agents: the team's size (membership tests beyond it answer no).
    """

    def __init__(self, num_agents: int = 0) -> None:
        self.num_agents = num_agents
        self.version = 0  # changes whenever the scripts do (clear, add, pop)
        self.clear()

    def clear(self, num_agents: int | None = None) -> None:
        """Drop every script (and start counting steps again)."""
        if num_agents is not None:
            self.num_agents = num_agents
        self._agents = np.zeros(0, dtype=np.int64)  # (k,) scripted agents, in the order they were scripted
        self._plan = np.zeros((0, 0), dtype=np.int64)  # (T, k) flat cells by step since the start (row t: step t)
        self._ends = np.zeros(0, dtype=np.int64)  # (k,) the step each script ends at (exclusive)
        self._step = 0  # steps taken since the start
        self._mask = np.zeros(self.num_agents, dtype=bool)
        self.version += 1

    @classmethod
    def from_dict(cls, scripts: dict[int, Sequence[int]], num_agents: int = 0) -> Scripts:
        """Scripts of ``{agent: cells for the next steps}``, in the dictionary's order."""
        out = cls(num_agents)
        for agent, cells in scripts.items():
            out.add([agent], np.asarray(cells, dtype=np.int64).reshape(-1, 1))
        return out

    def as_dict(self) -> dict[int, list[int]]:
        """``{agent: its cells for the next steps}``, in script order."""
        rest = self._plan[self._step:]
        return {a: rest[: e - self._step, i].tolist() for i, (a, e) in enumerate(zip(self._agents.tolist(), self._ends.tolist()))}

    def __len__(self) -> int:
        return len(self._agents)

    def __contains__(self, agent: object) -> bool:
        return isinstance(agent, (int, np.integer)) and 0 <= int(agent) < len(self._mask) and bool(self._mask[int(agent)])

    def __iter__(self) -> Iterator[int]:
        return iter(self._agents.tolist())

    @property
    def agents(self) -> IntArray:
        """``(k,)`` the scripted agents, in the order they were scripted (read-only)."""
        view = self._agents.view()
        view.setflags(write=False)
        return view

    def covers(self, agents: BoolArray) -> bool:
        """Whether every agent where ``agents`` (``(num_agents,)`` bool) holds has a script."""
        mask = np.zeros(len(agents), dtype=bool)
        n = min(len(mask), len(self._mask))
        mask[:n] = self._mask[:n]
        return bool((mask | ~np.asarray(agents, dtype=bool)).all())

    def pending(self) -> int:
        """Steps the longest script has left (0: none)."""
        return int(self._ends.max(initial=self._step)) - self._step

    def remaining_cells(self) -> IntArray:
        """Every cell a script still holds (repeats kept)."""
        rows = np.arange(self._step, len(self._plan))[:, None]
        return self._plan[self._step:][rows < self._ends[None, :]]

    def add(self, agents: Sequence[int] | IntArray, plan: IntArray, start: IntArray | None = None) -> None:
        """Script ``plan`` (``(T, len(agents))`` flat cells for the next ``T`` steps) for ``agents``.

        Given the ``(len(agents),)`` ``start`` cells, each agent's script ends with its last move
        (an agent that has arrived, or never moves, is free again at once). An agent scripted
        already gets the new script in its old place in the order.
        """
        ids = np.asarray(agents, dtype=np.int64).reshape(-1)
        plan = np.asarray(plan, dtype=np.int64).reshape(-1, len(ids))
        steps = len(plan)
        if start is None:
            length = np.full(len(ids), steps, dtype=np.int64)
        else:
            length = last_moves(np.vstack([np.asarray(start, dtype=np.int64).reshape(1, -1), plan]))
        keep = length > 0
        ids, plan, length = ids[keep], plan[:, keep], length[keep]
        if not len(ids):
            return
        rows = max(len(self._plan), self._step + steps)
        grown = np.full((rows, len(self._agents)), -1, dtype=np.int64)
        grown[: len(self._plan)] = self._plan
        self._plan = grown
        if int(ids.max()) >= len(self._mask):
            self._mask = np.concatenate([self._mask, np.zeros(int(ids.max()) + 1 - len(self._mask), dtype=bool)])
        column = {a: i for i, a in enumerate(self._agents.tolist())}
        new = []
        for j, a in enumerate(ids.tolist()):
            i = column.get(a)
            if i is None:
                new.append(j)
                continue
            self._plan[:, i] = -1
            self._plan[self._step : self._step + steps, i] = plan[:, j]
            self._ends[i] = self._step + length[j]
        if new:
            cols = np.full((rows, len(new)), -1, dtype=np.int64)
            cols[self._step : self._step + steps] = plan[:, new]
            self._plan = np.hstack([self._plan, cols])
            self._agents = np.concatenate([self._agents, ids[new]])
            self._ends = np.concatenate([self._ends, self._step + length[new]])
        self._mask[ids] = True
        self.version += 1

    def own_paths(self, current: IntArray, trailing: bool = False) -> tuple[BoolArray, IntArray]:
        """For each script (in script order): whether its agent's way from ``current`` (``(num_agents,)`` flat
        cells now) on, that cell included, is its own: no other script holds any cell of it (with ``trailing``:
        none holds a cell of it after the agent's first step there in its script, so the agent only ever follows
        another through a cell), and the steps until the agent's last move (0: it stays where it is)."""
        k = len(self._agents)
        if not k:
            return np.zeros(0, dtype=bool), np.zeros(0, dtype=np.int64)
        way = np.vstack([np.asarray(current, dtype=np.int64)[self._agents][None, :], self._plan[self._step:]])
        end = np.minimum(self._ends - self._step, len(way) - 1)  # each script's last row (row 0: the cell now)
        held = np.arange(len(way))[:, None] <= end[None, :]
        way = np.where(held, way, way[end, np.arange(k)])  # a script that ends sooner: its last cell stands in
        keys = (way * k + np.arange(k)[None, :]).ravel()  # (cell, script) per step, step-major
        pairs, first_at = np.unique(keys, return_index=True)
        _, last_at = np.unique(keys[::-1], return_index=True)
        first, last = first_at // k, len(way) - 1 - last_at // k  # each pair's first and last step
        cells, owners = np.divmod(pairs, k)
        by = np.lexsort((-last, cells))  # per cell, the latest holder first
        cells, owners, first, last = cells[by], owners[by], first[by], last[by]
        starts = np.flatnonzero(np.r_[True, cells[1:] != cells[:-1]])
        count = np.diff(np.r_[starts, len(cells)])
        second = np.full(len(starts), -1)  # each cell's second-latest holder's last step (-1: none)
        second[count > 1] = last[starts[count > 1] + 1]
        top, top_owner, second = np.repeat(last[starts], count), np.repeat(owners[starts], count), np.repeat(second, count)
        other = np.where(owners == top_owner, second, top)  # the latest step another script holds the cell
        ok = other < first if trailing else other < 0
        return np.bincount(owners[~ok], minlength=k) == 0, last_moves(way)

    def drop(self, agents: IntArray) -> None:
        """End the scripts of ``agents`` now (they are free again)."""
        gone = np.isin(self._agents, np.asarray(agents, dtype=np.int64))
        if gone.any():
            self._end(gone)
            self.version += 1

    def _end(self, gone: BoolArray) -> None:
        """Drop the scripts where ``gone`` (``(k,)`` in script order) holds; their agents are free again."""
        self._mask[self._agents[gone]] = False
        keep = ~gone
        self._agents, self._plan, self._ends = self._agents[keep], self._plan[:, keep], self._ends[keep]

    def peek(self) -> tuple[IntArray, IntArray]:
        """``(agents, cells)``: every scripted agent's next cell (nothing advances)."""
        return self.agents, self._next_cells()

    def pop(self) -> tuple[IntArray, IntArray]:
        """:meth:`peek`, then every script advances one step; the ended ones are dropped."""
        agents, cells = self._agents, self._next_cells()
        self._step += 1
        self.version += 1
        if len(agents):  # nothing scripted (most resolution steps): nothing to end
            done = self._ends <= self._step
            if done.any():
                self._end(done)
        return agents, cells

    def _next_cells(self) -> IntArray:
        """``(k,)`` each scripted agent's next cell, in script order."""
        return self._plan[self._step] if len(self._agents) else _NO_CELLS


def last_moves(way: IntArray) -> IntArray:
    """``(k,)`` for each column of ``way`` (``(T + 1, k)`` cells, row 0 where each agent stands now): the steps
    until its last move (0: it never moves)."""
    moved = way[1:] != way[:-1]
    return np.where(moved.any(axis=0), len(moved) - np.argmax(moved[::-1], axis=0), 0)
