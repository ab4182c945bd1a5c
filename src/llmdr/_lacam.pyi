"""Type stub of the compiled loops (``src/llmdr/_lacam.c``); see :mod:`llmdr.lacam`, :mod:`llmdr.pibt`,
:mod:`llmdr.distances`, :mod:`llmdr.joint`, :mod:`llmdr.observations` and :class:`llmdr.strategies.CellGraph`."""

from typing import Any

def search(nbr: Any, starts: Any, goals: Any, dist: Any, seed: int, node_limit: int, time_limit: float,
           refine: float, swap: int, mem_limit: int) -> tuple[int, bytes | None, int, int]: ...

def pibt_step(num_cells: int, current: Any, options: Any, k: int, pinned: Any, order: Any, settled: Any,
              fixed_order: Any) -> tuple[bytes, int]: ...

def bfs_grid(blocked: Any, width: int, goal: int, row: Any, far: int) -> int: ...

def joint_search(table: Any, dist: Any, start: int, parent: Any, max_depth: int, patience: int,
                 budget: int) -> tuple[list[int], bytes]: ...

def observe(obstacles: Any, static: Any, padded_width: int, radius: int, plan: Any, positions: Any, goal_flat: Any,
            priorities: Any, visible: Any, occupied: Any, out: Any) -> None: ...

def cost_field(table: Any, step_cost: Any, goal: int, limit: float, out: Any) -> None: ...
