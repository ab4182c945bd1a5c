"""Corridor-heavy map generators: connected free cells, one map per seed, corridors where promised."""

import numpy as np
import pytest

from llmdr import Grid, random_instance
from llmdr.distances import neighbour_table
from llmdr.generators import (
    connected_components,
    corridor_share,
    largest_component,
    maze_map,
    staircase_map,
    street_map,
)

MAKERS = {
    "maze": lambda seed: maze_map(33, 33, seed),
    "maze-wide-loops": lambda seed: maze_map(31, 41, seed, corridor=2, loops=0.2),
    "street": lambda seed: street_map(48, 48, seed),
    "staircase": lambda seed: staircase_map(32, 32, seed, gaps=3),
}


def _degrees(grid: Grid) -> np.ndarray:
    """Free 4-neighbours of each free cell."""
    nbr = neighbour_table(grid)[:, 1:]
    return (nbr[~grid.obstacles.reshape(-1)] >= 0).sum(axis=1)


@pytest.mark.parametrize("kind", sorted(MAKERS))
def test_free_cells_connected_and_one_map_per_seed(kind):
    make = MAKERS[kind]
    grid = make(3)
    labels = connected_components(grid)
    assert np.unique(labels[labels >= 0]).size == 1
    assert make(3) == grid and make(3).name == grid.name
    assert make(4) != grid and make(4).name != grid.name
    border = np.concatenate([grid.obstacles[0], grid.obstacles[-1], grid.obstacles[:, 0], grid.obstacles[:, -1]])
    assert border.all()
    inst = random_instance(grid, 32, seed=1)  # every generated map takes a 32-agent instance
    assert inst.num_agents == 32


def test_perfect_maze_is_a_tree_of_one_wide_corridors():
    grid = maze_map(33, 33, seed=0)
    assert grid.name == "maze-33-33-1-s0"
    free = int((~grid.obstacles).sum())
    assert free == 16 * 16 + (16 * 16 - 1)  # rooms plus one opened wall per tree edge
    assert int(_degrees(grid).sum()) // 2 == free - 1  # a tree: edges = cells - 1
    assert (_degrees(grid) == 1).sum() > 20  # dead ends
    assert corridor_share(grid) > 0.9


def test_maze_loops_open_extra_walls():
    perfect, braided = maze_map(33, 33, seed=0), maze_map(33, 33, seed=0, loops=0.5)
    assert braided.name == "maze-33-33-1-s0-l0.5"
    closed = (16 - 1) * 16 * 2 - (16 * 16 - 1)  # lattice edges not in the tree
    assert int((~braided.obstacles).sum()) - int((~perfect.obstacles).sum()) == round(0.5 * closed)


def test_street_map_has_one_wide_streets_dead_ends_and_pockets():
    grid = street_map(48, 48, seed=0)
    assert grid.name == "street-48-48-3-7-s0"
    assert not (~grid.obstacles[:-1, :-1] & ~grid.obstacles[1:, :-1] & ~grid.obstacles[:-1, 1:]
                & ~grid.obstacles[1:, 1:]).any()  # no free 2x2 square: every street is one wide
    assert (_degrees(grid) == 1).sum() >= 10
    assert corridor_share(grid) > 0.8
    assert street_map(48, 48, seed=0, dead_ends=0.0, pockets=0.0).name == "street-48-48-3-7-s0-d0-p0"


def test_staircase_walls_are_diagonals_with_the_asked_openings():
    grid = staircase_map(20, 26, seed=2, period=3, gaps=2)
    assert grid.name == "staircase-20-26-3-g2-s2"
    r, c = np.indices(grid.shape)
    inner = (r > 0) & (r < grid.height - 1) & (c > 0) & (c < grid.width - 1)
    wall_line = ((c - r) % 3 == 0) & inner
    for d in np.unique((c - r)[wall_line]):
        openings = ~grid.obstacles & wall_line & (c - r == d)
        assert openings.sum() <= 2
    assert not (~grid.obstacles & inner & ~wall_line & _touches_no_opening(grid, wall_line)
                & (_degree_map(grid) > 2)).any()  # away from openings: a one-wide zigzag


def _degree_map(grid: Grid) -> np.ndarray:
    out = np.zeros(grid.shape, dtype=np.int64)
    out[~grid.obstacles] = _degrees(grid)
    return out


def _touches_no_opening(grid: Grid, wall_line: np.ndarray) -> np.ndarray:
    opening = np.pad(~grid.obstacles & wall_line, 1)
    near = opening[:-2, 1:-1] | opening[2:, 1:-1] | opening[1:-1, :-2] | opening[1:-1, 2:]
    return ~near


def test_largest_component_and_corridor_share_on_a_tiny_map():
    obs = Grid.from_rows(["..@.", "..@.", "@@@."]).obstacles
    kept = largest_component(obs)
    assert Grid(kept).to_rows() == ["..@@", "..@@", "@@@@"]  # the 4-cell square beats the 3-cell strip
    assert corridor_share(Grid.from_rows(["...", ".@.", "..."])) == 1.0  # a ring: all degree 2
    assert corridor_share(Grid.from_rows(["...", "...", "..."])) == pytest.approx(4 / 9)  # corners only


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: maze_map(33, 33, corridor=0), "corridor >= 1"),
        (lambda: maze_map(2, 2), "holds no 1-wide maze room"),
        (lambda: street_map(30, 30, block=(4, 2)), "block"),
        (lambda: staircase_map(30, 30, period=2), "period >= 3"),
    ],
)
def test_bad_generator_arguments_say_which(call, message):
    with pytest.raises(ValueError, match=message):
        call()
