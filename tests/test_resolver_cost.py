"""The resolver's bounded work gives the same decisions as the full computations it replaces."""

import numpy as np

from llmdr import Env, random_instance, warehouse_map
from llmdr.distances import weighted_distance_field
from llmdr.strategies import CellGraph, LeadField


def test_a_bounded_lead_field_reads_like_the_full_one_wherever_the_lead_stands():
    """A lead inside the first search, at its edge, or beyond it: the values of its moves are exact."""
    grid = warehouse_map()
    env = Env(random_instance(grid, 40, seed=5, max_steps=100))
    graph = CellGraph.of(env)
    rng = np.random.default_rng(0)
    free = np.nonzero(~grid.obstacles.reshape(-1))[0]
    for agent in range(4):
        goal = int(env.goal_flat[agent])
        blocked = rng.choice(free, size=60, replace=False)
        blocked = blocked[blocked != goal]
        extra = np.zeros(env.num_cells)
        extra[blocked] = 10.0
        full = weighted_distance_field(env.neighbours, goal, extra) + extra
        for cell in rng.choice(free, size=20, replace=False):
            nxt = env.neighbours[cell]
            nxt = np.where(nxt < 0, cell, nxt)
            for reach in (4.0, full[cell] - rng.uniform(0, 11), full[cell] + 40):  # beyond, at the edge, inside
                field = LeadField(graph, goal, blocked, 10.0, reach=reach)
                assert field.after(int(cell), nxt).tolist() == full[nxt].tolist()
        assert np.isinf(LeadField(graph, goal, blocked, 10.0, reach=4.0).values).sum() > np.isinf(full).sum()
