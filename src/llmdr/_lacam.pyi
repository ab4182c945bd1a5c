"""Type stub of the compiled LaCAM search (``src/llmdr/_lacam.c``); see :mod:`llmdr.lacam`."""

from typing import Any

def search(nbr: Any, starts: Any, goals: Any, dist: Any, seed: int, node_limit: int, time_limit: float,
           refine: float, swap: int, mem_limit: int) -> tuple[int, bytes | None, int, int]: ...

def pibt_step(num_cells: int, current: Any, options: Any, k: int, pinned: Any, order: Any, settled: Any,
              fixed_order: Any) -> tuple[bytes, int]: ...

def bfs_grid(blocked: Any, width: int, goal: int, row: Any, far: int) -> int: ...
