"""Episode metrics: ISR, distinct deadlocked agents and involvements, and the run table that shows them."""

from __future__ import annotations

import numpy as np
from rich.console import Console

from llmdr import Grid, Instance, RunConfig, run_episode
from llmdr.cli.run import results_table
from llmdr.results import EpisodeResult, group_counts, individual_success_rate

# three agents on a 1x4 corridor, steps 0..2: agents 0 and 2 arrive at step 1, agent 1 never
PATHS = np.array([[[0, 0], [0, 1], [0, 1]], [[0, 3], [0, 3], [0, 3]], [[0, 2], [0, 2], [0, 2]]])
GOALS = np.array([[0, 1], [0, 0], [0, 2]])
EVENTS = [{"groups": [{"agent_id": [0, 1]}, {"agent_id": [1, 2]}]}, {"groups": [{"agent_id": [1, 0]}]}]


def test_measure_counts_distinct_agents_and_involvements_apart() -> None:
    r = EpisodeResult.measure("corridor", PATHS, GOALS, 3, EVENTS, detection_loops=4)
    assert (r.success, r.steps, r.makespan, r.sum_of_costs) == (False, 2, None, 1 + 3 + 0)
    assert r.isr == 2 / 3
    assert (r.deadlocks, r.deadlocked_agents, r.involvements) == (3, 3, 6)
    assert r.detection_loops == 4 and r.lower_bound == 3


def test_success_is_isr_one() -> None:
    arrived = PATHS[[0, 2]]
    r = EpisodeResult.measure("two", arrived, GOALS[[0, 2]], 1, [])
    assert (r.success, r.isr, r.makespan, r.deadlocked_agents, r.involvements) == (True, 1.0, 2, 0, 0)
    assert individual_success_rate(PATHS[:, :1], GOALS) == 1 / 3  # at step 0 only agent 2 is home
    assert group_counts([]) == group_counts([{"groups": []}])
    assert group_counts(EVENTS).involvements == 6


def test_run_records_the_counts_of_its_events() -> None:
    rows = ["........", "...@@...", "........", ".@....@.", ".@....@.", "........", "...@@...", "........"]
    inst = Instance(Grid.from_rows(rows), np.array([[5, 5], [0, 6], [4, 0], [4, 3], [2, 0], [2, 6]]),
                    np.array([[4, 2], [7, 0], [3, 3], [2, 5], [0, 3], [3, 5]]), max_steps=64, name="tiny")
    ep = run_episode(inst, RunConfig("llmdr", "greedy"))
    members = [a for e in ep.trajectory.events for g in e["groups"] for a in g["agent_id"]]
    assert ep.result.deadlocks >= 2
    assert ep.result.deadlocked_agents == len(set(members)) < ep.result.involvements == len(members)
    assert ep.result.isr == 1.0 and ep.trajectory.result["isr"] == 1.0


def test_run_table_shows_isr_and_distinct_agents_in_80_columns() -> None:
    base = EpisodeResult("demo", 48, False, 512, 5213, None, 184, isr=47 / 48, wall_time=0.49)
    llmdr = EpisodeResult("demo", 48, True, 184, 4422, 184, 184, isr=1.0, detection_loops=23, deadlocks=24,
                          deadlocked_agents=28, involvements=50, wall_time=0.37)
    console = Console(width=80, record=True, markup=False, highlight=False)
    console.print(results_table([("learned+shield", base), ("learned+llmdr", llmdr)]))
    lines = console.export_text().splitlines()
    head = next(line for line in lines if "method" in line)
    assert [c.strip() for c in head.strip("┃").split("┃")] == [
        "method", "success", "ISR", "EL", "SoC", "LB", "groups", "agents", "s"]
    rows = [[c.strip() for c in line.strip("│").split("│")] for line in lines if line.startswith("│")]
    assert rows == [["learned+shield", "no", "97.9%", "512", "5213", "184", "0", "0", "0.49"],
                    ["learned+llmdr", "yes", "100%", "184", "4422", "184", "24", "28", "0.37"]]
    assert max(len(line) for line in lines) <= 80
