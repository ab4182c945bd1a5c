"""The complete escalation: a recurring knot that strategized PIBT and the joint search do not
untie is planned with LaCAM in a local region (``RunConfig.complete``; off in paper mode)."""

import numpy as np
import pytest

from llmdr import (
    DeadlockGroup,
    Env,
    Grid,
    RunConfig,
    StrategizedPibt,
    Strategy,
    make_instance,
    random_instance,
    run_episode,
    validate_trajectory,
)
from llmdr.distances import UNREACHABLE
from llmdr.knots import make_knot
from llmdr.types import Role

# A one-wide corridor of 22 cells with a pocket two deep in its middle: two agents at each end,
# each pair's goals at the other end. All four must pass each other through the pocket.
CORRIDOR = ["......................", "@@@@@@@@@@.@@@@@@@@@@@", "@@@@@@@@@@.@@@@@@@@@@@"]
STARTS = [[0, 2], [0, 3], [0, 18], [0, 19]]
GOALS = [[0, 20], [0, 19], [0, 2], [0, 1]]


def corridor_knot(max_steps: int = 120):
    return make_instance(Grid.from_rows(CORRIDOR), STARTS, GOALS, max_steps=max_steps, name="corridor-knot")


def test_lacam_unties_a_corridor_knot_that_pibt_and_the_joint_search_cannot() -> None:
    inst = corridor_knot()
    without = run_episode(inst, RunConfig(method="llmdr", policy="greedy", complete=False))
    assert not without.result.success and without.result.steps == 120
    assert without.result.extra["decisions"]["planned"] == 0  # 4 agents: too many for the joint search
    validate_trajectory(without.trajectory.to_dict())
    episode = run_episode(inst, RunConfig(method="llmdr", policy="greedy", complete=True))
    validate_trajectory(episode.trajectory.to_dict())
    assert episode.result.success and episode.result.steps < 60
    assert episode.result.extra["decisions"]["planned"] > 0
    assert episode.trajectory.config["complete"] is True


def test_paper_mode_never_plans() -> None:
    inst = corridor_knot()
    for config in (RunConfig.paper(method="llmdr", policy="greedy"),
                   RunConfig.paper(method="llmdr", policy="greedy", complete=True)):  # complete needs escalate
        episode = run_episode(inst, config)
        assert not episode.result.success
        assert episode.result.extra["decisions"]["planned"] == 0


def recur(resolver: StrategizedPibt, env: Env, agents: tuple[int, ...], times: int) -> None:
    """Start the resolver ``times`` times on the same group at the same step (strikes 0, 1, 2, ...)."""
    for _ in range(times):
        resolver.start(env, [DeadlockGroup(agents, Strategy.RADIATION)])


def test_start_notes_name_the_planner_and_the_knot() -> None:
    env = Env(corridor_knot())
    resolver = StrategizedPibt(seed=0)
    recur(resolver, env, (0, 1, 2, 3), 3)  # strike 0: as detected; 1: leader; 2: too big to plan jointly
    assert resolver.start_notes() == {}
    recur(resolver, env, (0, 1, 2, 3), 1)  # strike 3: LaCAM
    notes = resolver.start_notes()
    assert notes["planned_by"] == ["lacam"]
    (knot,) = notes["knots"]
    assert (knot["planner"], knot["agents"], knot["status"]) == ("lacam", [0, 1, 2, 3], "solved")
    assert knot["region"] == 24 and knot["steps"] == resolver.pending() > 0
    resolver.step(env, np.full((4, 5), 0.2))
    assert resolver.roles() == {a: Role.PLANNED for a in range(4)}


def test_the_paper_resolver_plans_nothing() -> None:
    env = Env(corridor_knot())
    resolver = StrategizedPibt(escalate=False, complete=True)
    recur(resolver, env, (0, 1, 2, 3), 4)
    assert resolver.start_notes() == {} and resolver.pending() == 0


def test_a_knot_lacam_cannot_plan_is_not_tried_again_within_memory() -> None:
    # four agents in a closed corridor, goals in reverse order: no plan exists
    inst = make_instance(Grid.from_rows(["......"]), [[0, 0], [0, 1], [0, 2], [0, 3]],
                         [[0, 3], [0, 2], [0, 1], [0, 0]], max_steps=50)
    env = Env(inst)
    resolver = StrategizedPibt(memory=40)
    recur(resolver, env, (0, 1, 2, 3), 4)
    assert resolver.start_notes()["knots"][0]["status"] == "unsolvable"
    assert resolver.pending() == 0 and resolver._groups[0].strategy is Strategy.LEADER
    recur(resolver, env, (0, 1, 2, 3), 1)
    assert resolver.start_notes() == {}  # not tried again: leader


def test_make_knot_holds_the_agents_past_its_limit_and_gives_distinct_local_goals() -> None:
    # agents 0 and 1 head right along a corridor of 40 cells; agent 2 stands in their way
    inst = make_instance(Grid.from_rows(["." * 40, "@" * 5 + "." + "@" * 34]), [[0, 0], [0, 1], [0, 4]],
                         [[0, 39], [0, 38], [0, 10]], max_steps=100)
    env = Env(inst)
    knot = make_knot(env, [0, 1], limit=2, radius=2, path_length=6)
    assert knot is not None and knot.agents == (0, 1)
    # the region: cells within 2 of the agents and of their next 6 path cells (columns 0..9), the pocket
    assert knot.cells.tolist() == list(range(10)) + [45]
    local = knot.box.local  # the problem lives on the box around the seeds (local indices)
    assert knot.blocked[local(np.array([4]))].all() and not knot.blocked[local(np.array([0, 1, 2, 3, 5, 45]))].any()
    # agent 2 cuts the corridor: the agents' local goals are the reachable cells nearest their goals
    assert knot.flat(knot.goals).tolist() == [2, 3] and knot.flat(knot.starts).tolist() == [0, 1]
    d = knot.dist[0, local(np.array([2, 0, 5]))]
    assert d.tolist()[:2] == [0, 2] and d[2] == UNREACHABLE
    assert knot.dist.shape == (2, len(knot.box.cells)) and len(knot.box.cells) < env.num_cells
    grown = make_knot(env, [0, 1], limit=3, radius=2, path_length=6)
    assert grown is not None and grown.agents == (0, 1, 2) and not grown.blocked[grown.box.local(np.array([4]))].any()
    # goals beyond the region: the cells nearest them, distinct; the agent nearest its goal claims first
    assert grown.flat(grown.goals).tolist() == [7, 8, 9]
    assert grown.dist[0, grown.box.local(np.array([7, 0, 45]))].tolist() == [0, 7, 3]


def test_a_knot_too_tight_for_its_region_is_planned_again_in_a_larger_one(monkeypatch) -> None:
    """Two pairs that must swap inside a long one-wide aisle: the first region is the aisle
    alone, where LaCAM proves the knot unsolvable; the retry's region reaches the corridors at
    both ends, and LaCAM (compiled or Python) plans it there."""
    rows = ["........."] + ["@@@@.@@@@"] * 14 + ["........."]
    inst = make_instance(Grid.from_rows(rows), [(6, 4), (7, 4), (8, 4), (9, 4)], [(7, 4), (6, 4), (9, 4), (8, 4)],
                         max_steps=200)
    for impl in ("compiled", "python"):
        monkeypatch.setenv("LLMDR_LACAM", impl)
        env, resolver = Env(inst), StrategizedPibt(complete=True)
        recur(resolver, env, (0, 1, 2, 3), 4)  # strike 3: four agents, too many for the joint search
        knots = resolver.start_notes()["knots"]
        assert [(k["planner"], k["status"]) for k in knots] == [("lacam", "unsolvable"), ("lacam", "solved")], impl
        assert knots[1]["region"] > knots[0]["region"] == 10
        assert resolver.pending() > 0  # the plan runs as fixed moves


def test_the_plan_of_everyone_holds_agents_on_their_goals_to_its_end():
    """A policy that steps agents off their goals could undo the plan of everyone at each step: the plan
    scripts every agent, one already on its goal included, for its whole length."""
    import numpy as np

    from llmdr import Grid, make_instance
    from llmdr.env import Env
    from llmdr.strategies import StrategizedPibt

    inst = make_instance(Grid.from_rows([".....", "....."]), [[0, 0], [0, 4]], [[0, 1], [0, 4]], max_steps=8)
    env = Env(inst)
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(env, stalled=True)
    assert set(resolver._scripts) == {0, 1}  # agent 1 stands on its goal and is held there
    scripts = resolver._scripts.as_dict()
    assert scripts[1] == [4] * len(scripts[0])
    probs = np.full((2, 5), 0.05)
    probs[1, 3] = 0.8  # the policy would walk agent 1 off its goal (left)
    assert resolver.step(env, probs).tolist() == [1, 4]


def _line(length: int):
    """One agent at the start of a free row of ``length + 1`` cells, its goal at the end: lower bound ``length``."""
    return make_instance(Grid.from_rows(["." * (length + 1)]), [[0, 0]], [[0, length]], max_steps=10 * length)


def _open_field(length: int):
    """The same agent and goal on a three-row field (no corridor cells but the corners): lower bound ``length``."""
    return make_instance(Grid.from_rows(["." * (length + 1)] * 3), [[1, 0]], [[1, length]], max_steps=10 * length)


@pytest.mark.parametrize("corridor", [False, True])
def test_a_team_falling_behind_is_flagged_once_its_makespan_bound_grows_over_the_window(corridor: bool) -> None:
    """``step + longest distance`` growing more than the rate per step over the window, past a multiple of the
    lower bound: lagging. On an open map LAG_RATE, LAG_WINDOW and LAG_OVER; in a one-wide corridor the
    sooner check (CORRIDOR_LAG_*)."""
    from types import SimpleNamespace

    from llmdr import strategies
    from llmdr.generators import corridor_share

    make = _line if corridor else _open_field
    assert (corridor_share(make(90).grid) >= strategies.CORRIDOR_SHARE) == corridor
    window, rate, over = ((strategies.CORRIDOR_LAG_WINDOW, strategies.CORRIDOR_LAG_RATE, strategies.CORRIDOR_LAG_OVER)
                          if corridor else (strategies.LAG_WINDOW, strategies.LAG_RATE, strategies.LAG_OVER))
    assert strategies.lag_check(make(90).grid) == (window, rate, over)
    allowed = int(rate * window)  # growth up to this is not lagging
    resolver = StrategizedPibt()
    instance = make(90)  # the lower bound: 100 + growth is past the multiple of it

    def at(step: int, longest: int) -> bool:
        return resolver._lagging(SimpleNamespace(step_count=step, instance=instance), np.array([0, longest]))

    assert not at(0, 100)  # no history a window old yet
    assert not at(window - 1, 100 - (window - 1) + allowed + 5)
    assert not at(window, 100 - window + allowed)  # bound 100 + allowed: just within the rate
    assert at(window + 4, 100 - (window + 4) + allowed + 3)  # grown past it
    assert at(window + 8, 100 - (window + 8) + allowed + 9)  # and still (no plan is refused: none is held back)
    instance = make(int(1000 / over))  # the same growth, still far below the lower bound's multiple: not lagging
    assert not at(2 * window + 60, 300)


def test_the_same_slow_loss_is_lag_in_a_corridor_and_not_on_an_open_map() -> None:
    """The makespan bound grows by 3 over 16 steps, 5 % above the lower bound: in a one-wide corridor that is
    lag (the policy cannot make the steps up there), on an open map it is not yet."""
    from types import SimpleNamespace

    def lagging(instance) -> bool:
        resolver = StrategizedPibt()
        checks = [resolver._lagging(SimpleNamespace(step_count=step, instance=instance), np.array([0, 102 - step + 3 * step // 16]))
                  for step in range(0, 17, 4)]
        return checks[-1] and not any(checks[:-1])

    assert lagging(_line(100))
    assert not lagging(_open_field(100))


def test_a_lagging_team_gets_a_refined_plan_of_everyone() -> None:
    env = Env(corridor_knot())
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(env, stalled=False, lagging=True)
    note = resolver.start_notes()["knots"][-1]
    assert note["trigger"] == "lag" and note["status"] == "solved" and set(resolver._scripts) == {0, 1, 2, 3}
    first = StrategizedPibt()
    assert first._plan_everyone(env, stalled=True)  # a stalled team gets LaCAM's first plan
    assert note["steps"] <= first.start_notes()["knots"][-1]["steps"]


def _stalled_team() -> tuple[Env, StrategizedPibt]:
    """The corridor knot's team with no progress for STALL_STEPS steps (its state kept, the clock moved on)."""
    from llmdr import strategies
    from llmdr.env import EnvSnapshot

    env = Env(corridor_knot())
    resolver = StrategizedPibt()
    resolver.start(env, ())  # a resolution (with no groups): progress so far is the best
    env.restore(EnvSnapshot(env.positions.copy(), strategies.STALL_STEPS))
    return env, resolver


def test_no_check_between_resolutions_before_the_first_resolution() -> None:
    from llmdr import strategies
    from llmdr.env import EnvSnapshot

    env = Env(corridor_knot())
    resolver = StrategizedPibt()
    for step in (0, strategies.STALL_STEPS, 3 * strategies.STALL_STEPS):
        env.restore(EnvSnapshot(env.positions.copy(), step))
        assert not resolver.plan_between(env)  # no resolution yet: the loop is the base policy's


def test_a_team_that_stalls_between_resolutions_gets_a_plan_of_everyone() -> None:
    env, resolver = _stalled_team()
    assert resolver.plan_between(env)
    assert resolver.decides_all(env) and resolver.pending() > 0 and resolver.roles() == {}
    notes = resolver.start_notes()
    assert notes["planned_by"] == ["lacam"] and notes["knots"][-1]["trigger"] == "stall"
    assert not resolver.plan_between(env)  # a plan of everyone runs: nothing to check


def test_the_check_between_resolutions_is_off_in_the_paper_loop_and_with_its_switch(monkeypatch) -> None:
    from llmdr import strategies

    env, _ = _stalled_team()
    for off in (StrategizedPibt(escalate=False), StrategizedPibt(complete=False)):
        assert not off.plan_between(env)
    monkeypatch.setattr(strategies, "LAG_BETWEEN", False)
    env, resolver = _stalled_team()
    assert not resolver.plan_between(env) and not resolver._scripts


def test_a_team_lagging_with_no_deadlock_in_sight_is_planned_between_resolutions(monkeypatch) -> None:
    """A 32-agent maze (one-wide corridors): the team falls behind while no window shows a deadlock, or while a
    knot plan runs; the progress check fixes a plan of everyone (an event with no groups, ``progress+lacam``)
    earlier than a resolution would have, and the episode is shorter than with the check off."""
    from llmdr import strategies
    from llmdr.generators import maze_map

    inst = random_instance(maze_map(49, 49, seed=0, corridor=1, loops=0.1), 32, seed=0)
    config = RunConfig(method="llmdr", policy="learned", detector="rules", detection_window=4, plan_length=16)
    on = run_episode(inst, config)
    validate_trajectory(on.trajectory.to_dict())
    progress = [e for e in on.trajectory.events if e["decided_by"] == "progress+lacam"]
    assert on.result.success and progress and all(e["groups"] == [] for e in progress)
    triggers = [k["trigger"] for e in progress for k in e["info"]["resolver"]["knots"]]
    assert set(triggers) <= {"lag", "stall", "refine"} and {"lag", "stall"} & set(triggers)
    monkeypatch.setattr(strategies, "LAG_BETWEEN", False)
    off = run_episode(inst, config)
    assert not any(e["decided_by"].startswith("progress") for e in off.trajectory.events)
    assert on.result.steps < off.result.steps


def test_a_plan_of_everyone_that_pogemas_priority_rule_would_cut_runs_with_a_wait():
    """POGEMA moves agents in index order: agent 0 cannot follow agent 1 into the cell it leaves. LaCAM's plan
    (both step right together) would be cut under POGEMA's rules, so it runs as those rules can run it: 1 steps
    first and 0 waits one step (and 1 leaves the map on its goal); under the paper's rules the plan stands as it
    is. The same moves with the leader first in index order are not cut."""
    from llmdr.env import PogemaEnv

    row = Grid.from_rows(["....", "@@@@"])
    inst = make_instance(row, [[0, 0], [0, 1]], [[0, 2], [0, 3]], max_steps=20)
    follow = np.array([[0, 1], [1, 2], [2, 3]])  # (step, agent) flat cells: 0 follows 1
    assert PogemaEnv(inst).cuts_plan(np.array([0, 1]), follow) and not Env(inst).cuts_plan(np.array([0, 1]), follow)
    leader_first = make_instance(row, [[0, 1], [0, 0]], [[0, 3], [0, 2]], max_steps=20)
    assert not PogemaEnv(leader_first).cuts_plan(np.array([1, 0]), follow)  # 1 follows 0: allowed

    paper = StrategizedPibt()
    assert paper._plan_everyone(Env(inst), stalled=True)
    assert paper.start_notes()["knots"][-1]["status"] == "solved" and paper._scripts.as_dict() == {0: [1, 2], 1: [2, 3]}
    pogema = StrategizedPibt()
    assert pogema._plan_everyone(PogemaEnv(inst), stalled=True)
    note = pogema.start_notes()["knots"][-1]
    assert note["status"] == "solved" and note["steps"] == 3
    assert pogema._scripts.as_dict() == {0: [0, 1, 2], 1: [2, 3, 3]}
    assert not PogemaEnv(inst).cuts_plan(np.array([0, 1]), np.array([[0, 1], [0, 2], [1, 3], [2, 3]]))


def test_the_joint_search_plans_a_knot_in_pogemas_order_under_its_rules():
    """Two agents in a row, both heading right: under the paper's rules both step at once (0 follows 1);
    under POGEMA's, where 0 may not follow the higher-indexed 1, the joint search lets 1 go first, and the
    plan is not cut. A knot plan the rules would cut is noted ``cut`` and not fixed (checked by
    ``Env.cuts_plan``, as for a plan of everyone)."""
    from llmdr.env import PogemaEnv

    inst = make_instance(Grid.from_rows(["....", "@@@@"]), [[0, 0], [0, 1]], [[0, 2], [0, 3]], max_steps=20)
    plans = {}
    for env in (Env(inst), PogemaEnv(inst)):
        resolver = StrategizedPibt()
        assert resolver._plan_joint(env, [0, 1])
        assert resolver.start_notes()["knots"][-1]["status"] == "solved"
        plans[env.semantics if hasattr(env, "semantics") else "dhc"] = resolver._scripts.as_dict()
    assert plans["dhc"] == {0: [1, 2], 1: [2, 3]}
    assert plans["pogema"][1][0] == 2 and plans["pogema"][0][0] == 0  # 1 steps first, 0 waits one step
    assert PogemaEnv(inst).cuts_plan(np.array([0, 1]), np.array([[0, 1], [1, 2], [2, 3]]))


def test_knot_bfs_levels_compiled_equal_the_numpy_search(monkeypatch):
    """Multi-source BFS levels over allowed cells, with and without a radius, sources blocked or repeated."""
    from llmdr.distances import neighbour_table
    from llmdr.generators import random_map
    from llmdr.knots import bfs_levels
    from llmdr.native import MODULE

    if MODULE is None:
        pytest.skip("the compiled module is not built")
    rng = np.random.default_rng(2)
    for seed in range(6):
        grid = random_map(15, 22, 0.25, seed=seed)
        table = neighbour_table(grid)
        for radius in (None, 0, 2, 5):
            allowed = (table[:, 0] >= 0) & (rng.random(len(table)) < 0.85)
            sources = rng.integers(0, len(table), size=int(rng.integers(1, 6)))
            sources = np.concatenate([sources, sources[:1]])
            compiled = bfs_levels(table, sources, allowed, radius)
            monkeypatch.setenv("LLMDR_BFS", "python")
            twin = bfs_levels(table, sources, allowed, radius)
            monkeypatch.delenv("LLMDR_BFS")
            assert compiled.tolist() == twin.tolist()


class StepKeepingPolicy:
    """A policy whose state is the step it expects to be asked next (like POGEMA's A*, whose state is where the
    agents were): asked at another step without its state set to match, it raises."""

    def __init__(self, policy) -> None:
        self.policy, self.name, self.expected, self.calls = policy, policy.name, 0, 0

    def reset(self, instance) -> None:
        self.policy.reset(instance)
        self.expected = 0

    def action_probs(self, env: Env):
        if env.step_count != self.expected:
            raise AssertionError(f"asked at step {env.step_count} with the state of step {self.expected}")
        self.calls += 1
        self.expected = env.step_count + 1
        return self.policy.action_probs(env)

    def get_state(self):
        return self.policy.get_state(), self.expected

    def set_state(self, state) -> None:
        inner, self.expected = state
        self.policy.set_state(inner)


def test_a_plan_of_everyone_fixed_part_way_through_a_resolution_asks_the_policy_at_the_current_state(
        monkeypatch) -> None:
    """The progress check fires while a knot plan runs past its resolution's length: the look-ahead's first
    output (and the policy state it left) belong to the resolution's first step and must not be reused."""
    import sys

    from llmdr import make_policy, runner

    fired: list[str] = []  # the runner's function that got each plan (``_resolve``: part way through a resolution)
    real = runner.plan_between

    def spy(resolver, env):
        planned = real(resolver, env)
        if planned:
            fired.append(sys._getframe(1).f_code.co_name)
        return planned

    monkeypatch.setattr(runner, "plan_between", spy)
    inst = corridor_knot(max_steps=200)
    config = RunConfig(method="llmdr", policy="greedy", detector="rules", detection_window=4, plan_length=16)
    policy = StepKeepingPolicy(make_policy("greedy"))
    episode = run_episode(inst, config, policy=policy)
    validate_trajectory(episode.trajectory.to_dict())
    assert "_resolve" in fired and episode.result.success and policy.calls > 0


def _team_with_a_long_plan(wait: int = 20):
    """The stalled corridor team running a plan of everyone that first waits ``wait`` steps (the clock moved on
    to when the plan may be tried again)."""
    from dataclasses import replace

    from llmdr import strategies
    from llmdr.env import EnvSnapshot

    env, resolver = _stalled_team()
    team, found = resolver._solve_everyone(env, refine=True)
    padded = np.vstack([np.repeat(found.plan[:1], wait, axis=0), found.plan])
    assert resolver._fix_everyone(env, team, replace(found, plan=padded), "lag")
    env.restore(EnvSnapshot(env.positions.copy(), env.step_count + strategies.REFINE_EVERY))
    return env, resolver, len(found.plan) - 1


def test_a_running_plan_of_everyone_is_replaced_by_a_shorter_one() -> None:
    env, resolver, shortest = _team_with_a_long_plan()
    left = resolver.pending()
    assert resolver.decides_all(env) and left == shortest + 20
    assert resolver.plan_between(env)  # LaCAM from here needs fewer steps than the plan has left
    note = resolver.start_notes()["knots"][-1]
    assert note["trigger"] == "refine" and note["replaces"] == left and note["steps"] == resolver.pending() < left
    assert resolver.decides_all(env) and resolver.roles() == {}


def test_a_plan_of_everyone_is_tried_again_only_when_due_and_then_later_after_no_gain(monkeypatch) -> None:
    from llmdr import strategies
    from llmdr.env import EnvSnapshot

    env, resolver, _ = _team_with_a_long_plan()
    early = Env(env.instance)
    early.restore(EnvSnapshot(env.positions.copy(), env.step_count - 1))
    assert not resolver.plan_between(early)  # not due yet
    monkeypatch.setattr(strategies, "REFINE_EVERY", 0)
    assert not resolver.plan_between(env)  # switched off
    monkeypatch.undo()
    assert resolver.plan_between(env)
    gap = resolver._refine_gap
    later = Env(env.instance)
    later.restore(EnvSnapshot(env.positions.copy(), env.step_count + gap))
    assert not resolver.plan_between(later)  # the plan now is as short as LaCAM makes it: no gain, nothing fixed
    assert resolver._refine_gap == 2 * gap


def test_a_knot_plan_that_happens_to_cover_everyone_is_not_refined() -> None:
    from llmdr import strategies
    from llmdr.env import EnvSnapshot

    env = Env(corridor_knot())
    resolver = StrategizedPibt()
    resolver.start(env, ())
    team, found = resolver._solve_everyone(env, refine=True)
    resolver._scripts.add(team, np.vstack([np.repeat(found.plan[:1], 20, axis=0), found.plan[1:]]))
    env.restore(EnvSnapshot(env.positions.copy(), 4 * strategies.REFINE_EVERY))
    assert resolver.decides_all(env) and not resolver.plan_between(env)


def test_a_refined_plan_of_everyone_searched_with_more_seeds_keeps_the_shortest(monkeypatch) -> None:
    from dataclasses import replace

    from llmdr import strategies

    env, resolver = _stalled_team()
    real = strategies.lacam_solve
    seeds: list[int] = []
    lengths: list[int] = []

    def solve(*args, seed: int, **kwargs):
        seeds.append(seed)
        found = real(*args, seed=seed, **kwargs)
        wait = 5 if len(seeds) == 1 else 0  # the first seed's plan made longer
        found = replace(found, plan=np.vstack([np.repeat(found.plan[:1], wait, axis=0), found.plan]))
        lengths.append(len(found.plan))
        return found

    monkeypatch.setattr(strategies, "lacam_solve", solve)
    _, one = resolver._solve_everyone(env, refine=True)
    assert len(seeds) == 1  # the shipped setting: one seed, as before
    monkeypatch.setattr(strategies, "EVERYONE_SEEDS", 2)
    seeds.clear()
    lengths.clear()
    _, two = resolver._solve_everyone(env, refine=True)
    assert len(seeds) == 2 and seeds[0] != seeds[1] and len(two.plan) == min(lengths) < len(one.plan)


def test_a_knot_on_a_large_map_is_a_problem_on_its_box_alone() -> None:
    """A knot's problem lives on the box around its seeds: its tables grow with the region, not with the map,
    and its LaCAM plan (on the box) maps back to legal moves on the map."""
    from llmdr import random_instance, random_map
    from llmdr.lacam import solve

    env = Env(random_instance(random_map(256, 256, 0.2, seed=0), 32, seed=0))
    gap = np.abs(env.positions - env.positions[0]).sum(axis=1)
    gap[0] = gap.max() + 1
    knot = make_knot(env, [0, int(np.argmin(gap))], limit=6, radius=3, path_length=8, max_cells=150)
    assert knot is not None
    assert knot.dist.shape == (len(knot.agents), len(knot.box.cells)) and len(knot.box.cells) < env.num_cells // 10
    assert len(knot.cells) <= 150 and (knot.flat(knot.starts) == env.flat_positions[list(knot.agents)]).all()
    found = solve(knot.box.table, knot.starts, knot.goals, knot.dist, time_limit=5.0, node_limit=2_000,
                  blocked=knot.blocked.astype(np.int64))
    assert found.status == "solved" and found.plan is not None
    plan = knot.flat(found.plan)
    assert (plan[-1] == knot.flat(knot.goals)).all()
    for t in range(len(plan) - 1):
        assert (env.neighbours[plan[t]] == plan[t + 1][:, None]).any(axis=1).all()


def _pocket_and_passer() -> Env:
    """Agent 0 crosses a row from (0, 0) to (0, 5); agent 1, in a pocket below (0, 1), goes one step down it."""
    grid = Grid.from_rows(["......", "@.@@@@", "@.@@@@"])
    return Env(make_instance(grid, [[0, 0], [1, 1]], [[0, 5], [2, 1]], max_steps=30))


def test_a_plan_of_everyone_hands_back_an_agent_whose_way_is_its_own_and_keeps_it_off_the_scripts_cells(monkeypatch):
    """Agent 1's way (down the pocket) holds no cell of agent 0's script: it is handed back to the policy at once,
    and while agent 0 still needs the pocket's mouth the policy cannot step it there (the plan would be blocked);
    once it is behind the plan's time for it, it is led to its goal."""
    from llmdr import strategies

    monkeypatch.setattr(strategies, "RELEASE_SLACK", 1)
    monkeypatch.setattr(strategies, "RELEASE_EVERY", 1)
    monkeypatch.setattr(strategies, "CORRIDOR_SHARE", 2.0)  # this small map counts as open (no corridor map is)
    env = _pocket_and_passer()
    resolver = StrategizedPibt(pace=False)  # agent 1 follows the policy alone (no pace lead once it is off its goal)
    assert resolver._plan_everyone(env, stalled=True)
    assert list(resolver._scripts) == [0] and not resolver.decides_all(env) and resolver.fixed_step(env) is None
    up = np.full((2, 5), 0.05)
    up[1, 1] = 0.8  # the policy would step agent 1 up into the row agent 0 is about to cross
    mouth = env.width * 0 + 1
    cells, roles = [], []
    for _ in range(5):
        nxt = resolver.step(env, up)
        roles.append(resolver.roles())
        env.move_to(nxt)
        cells.append(int(env.flat_positions[1]))
    pocket, goal = env.width * 1 + 1, env.width * 2 + 1
    assert all(r[0] is Role.PLANNED for r in roles) and 1 not in roles[0]  # the policy's at first
    assert cells[0] == pocket and mouth not in cells  # it cannot step up into the mouth agent 0 enters
    # one step behind the plan's arrival, it is led along its shortest path (the plan's slack is not its to lose)
    assert roles[1][1] is Role.LEAD and cells[1] == goal
    assert env.positions[0].tolist() == [0, 5] and resolver.pending() == 0  # the plan ran to its end


def test_the_makespan_setting_agents_and_agents_on_shared_ways_stay_planned():
    """With the shipped slack, an agent arriving near the plan's end is not handed back; nor is one on its goal, nor
    one whose way another script needs."""
    env = _pocket_and_passer()  # agent 0's plan is 5 steps long: agent 1 arrives within the slack of its end
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(env, stalled=True)
    assert set(resolver._scripts) == {0, 1} and resolver.decides_all(env)
    knot = Env(corridor_knot())
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(knot, stalled=True)
    assert set(resolver._scripts) == {0, 1, 2, 3}  # the four share the corridor: nobody's way is its own


def test_an_agent_on_its_goal_is_held_to_a_plan_of_everyone_even_when_its_way_is_its_own(monkeypatch):
    from llmdr import strategies

    monkeypatch.setattr(strategies, "RELEASE_SLACK", 0)
    monkeypatch.setattr(strategies, "CORRIDOR_SHARE", 2.0)
    parked = Env(make_instance(Grid.from_rows(["......", "@.@@@@"]), [[0, 0], [1, 1]], [[0, 5], [1, 1]], max_steps=30))
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(parked, stalled=True)
    assert 1 in resolver._scripts  # to the plan's end (the policy could step it off its goal, into the row)


def test_handing_back_lets_the_policy_decide_more_of_an_episode(monkeypatch):
    """40 agents on a random map: with hand-backs, some steps of a plan of everyone have agents the policy drives
    next to planned ones, the policy decides more agent-steps, and the episode is valid and succeeds either way."""
    from llmdr import strategies
    from llmdr.generators import random_map
    from llmdr.types import DECIDER_CODE

    inst = random_instance(random_map(24, 24, 0.25, seed=2), 40, seed=0)
    config = RunConfig(method="llmdr", policy="learned", detector="rules", detection_window=4, plan_length=16)
    on = run_episode(inst, config)
    monkeypatch.setattr(strategies, "RELEASE", False)
    off = run_episode(inst, config)
    for ep in (on, off):
        validate_trajectory(ep.trajectory.to_dict())
        assert ep.result.success
    planned = (on.deciders == DECIDER_CODE["planned"]).any(axis=0)
    policy = (on.deciders == DECIDER_CODE["policy"]).any(axis=0)
    assert (planned & policy).any()
    share = [ep.result.extra["decisions"]["policy"] / sum(ep.result.extra["decisions"].values()) for ep in (on, off)]
    assert share[0] > share[1]


def test_an_agent_handed_back_that_falls_too_far_behind_gets_a_new_plan_of_everyone():
    """48 agents on a random map: an agent handed back cannot reach its goal before the plan ends; LaCAM plans
    everyone again at once (a ``late`` note) instead of letting the plan end with the team short of its goals."""
    from llmdr.generators import random_map

    inst = random_instance(random_map(32, 32, 0.3, seed=1), 48, seed=3)
    config = RunConfig(method="llmdr", policy="learned", detector="rules", detection_window=4, plan_length=16)
    ep = run_episode(inst, config)
    validate_trajectory(ep.trajectory.to_dict())
    notes = [k for e in ep.trajectory.events for k in e["info"].get("resolver", {}).get("knots", [])]
    late = [k for k in notes if k.get("trigger") == "late"]
    assert ep.result.success and late and all(k["status"] == "solved" and "replaces" in k for k in late)


def test_no_agent_is_handed_back_on_a_map_of_one_wide_corridors():
    from llmdr.generators import maze_map

    inst = random_instance(maze_map(49, 49, seed=0, corridor=1, loops=0.1), 32, seed=0)
    env = Env(inst)
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(env, stalled=True)
    assert resolver.decides_all(env) and not resolver._hands_back


def test_no_agent_is_handed_back_in_a_team_larger_than_the_limit(monkeypatch):
    from llmdr import strategies

    monkeypatch.setattr(strategies, "RELEASE_SLACK", 1)
    monkeypatch.setattr(strategies, "CORRIDOR_SHARE", 2.0)
    monkeypatch.setattr(strategies, "RELEASE_AGENTS", 1)  # the pocket's two agents are one too many
    env = _pocket_and_passer()
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(env, stalled=True)
    assert set(resolver._scripts) == {0, 1} and not resolver._hands_back
