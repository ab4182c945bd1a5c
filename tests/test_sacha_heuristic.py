"""SACHA's heuristic channel: the published ``map`` scaling and the ``view`` scaling llmdr's weights are trained on."""

from __future__ import annotations

import numpy as np
import pytest

from llmdr.distances import distance_fields
from llmdr.grid import Grid
from llmdr.instance import Instance
from llmdr.learned.team_obs import TEAM_ARCHS, SachaObservation, TeamInputs


def corridor_instance() -> Instance:
    """A 5x12 room with a wall from row 0 to row 3 at column 6 (the goal side reached around its foot)."""
    obstacles = np.zeros((5, 12), dtype=bool)
    obstacles[0:4, 6] = True
    return Instance(Grid(obstacles), np.array([[1, 4], [1, 2]]), np.array([[1, 8], [0, 0]]))


def test_view_heuristic_is_the_distance_relative_to_the_observer_over_the_window() -> None:
    inst = corridor_instance()
    obs = SachaObservation(radius=4, k_obs=2, heuristic="view")
    obs.reset(inst)
    slots = obs.observe(inst.starts)
    fields = distance_fields(inst.grid, [(1, 8), (0, 0)])
    r = 4
    own = slots[0, 0, 2]  # agent 0's own goal, seen from its own cell (1, 4): window rows -3..5, cols 0..8
    assert own[r, r] == 0.0
    for (dr, dc) in ((0, -1), (1, 0), (-1, 0)):
        cell = (1 + dr, 4 + dc)
        assert own[r + dr, r + dc] == pytest.approx((fields[0][cell] - fields[0][1, 4]) / (2 * r))
    assert own[r, r + 2] == 1.0  # the wall at (1, 6): unreachable
    assert own[0, 0] == 1.0  # outside the map
    assert (np.abs(own) <= 1.0).all()
    other = slots[0, 1, 2]  # agent 1's goal (0, 0), seen through agent 0's window, relative to agent 0's cell
    assert other[r, r - 2] == pytest.approx((fields[1][1, 2] - fields[1][1, 4]) / (2 * r))
    assert slots[0, 1, 1, r, r - 2] == 1.0  # agent 1 stands at (1, 2)


def test_map_heuristic_is_the_published_scaling() -> None:
    inst = corridor_instance()
    obs = SachaObservation(radius=4, k_obs=2)  # default: as published
    obs.reset(inst)
    slots = obs.observe(inst.starts)
    fields = distance_fields(inst.grid, [(1, 8)])
    assert slots[0, 0, 2, 4, 4] == pytest.approx(fields[0][1, 4] / 144)
    assert slots[0, 0, 2, 4, 6] == 1.0  # the wall


def test_team_inputs_pass_the_heuristic_and_unknown_ones_fail() -> None:
    inst = corridor_instance()
    inputs = TeamInputs(TEAM_ARCHS["sacha"], 4, 2, "view")
    inputs.reset(inst)
    assert inputs.build(inst.starts, np.full(2, -1))["obs"][0, 0, 2, 4, 4] == 0.0
    with pytest.raises(ValueError, match="heuristic must be one of"):
        SachaObservation(heuristic="global")
