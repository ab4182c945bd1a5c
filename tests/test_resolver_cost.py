"""The resolver's bounded work gives the same decisions as the full computations it replaces."""

import numpy as np

from llmdr import Env, random_instance, warehouse_map
from llmdr.distances import weighted_distance_field
from llmdr.strategies import CellGraph, LeadField, LeadLookup


def test_a_bounded_lead_field_reads_like_the_full_one_wherever_the_lead_stands():
    """A lead at its anchor, walking its shortest path, or pushed anywhere else: the values of its moves
    are the full map's; the search covers less than the whole map, and only a push searches again."""
    grid = warehouse_map()
    env = Env(random_instance(grid, 40, seed=5, max_steps=100))
    graph = CellGraph.of(env)
    rng = np.random.default_rng(0)
    free = np.nonzero(~grid.obstacles.reshape(-1))[0]

    def moves(cell: int) -> np.ndarray:
        nxt = env.neighbours[cell]
        return np.where(nxt < 0, cell, nxt)

    for agent in range(4):
        goal = int(env.goal_flat[agent])
        blocked = rng.choice(free, size=60, replace=False)
        blocked = blocked[blocked != goal]
        extra = np.zeros(env.num_cells)
        extra[blocked] = 10.0
        full = weighted_distance_field(env.neighbours, goal, extra) + extra
        for anchor in rng.choice(free, size=6, replace=False).tolist():
            field = LeadField(graph, goal, blocked, 10.0, anchor)
            assert len(field.cells) < np.isfinite(full).sum()
            cell = anchor
            while cell != goal:  # down the field: no new search
                nxt = moves(cell)
                assert field.after(cell, nxt).tolist() == full[nxt].tolist()
                cell = int(nxt[np.argmin(full[nxt])])
            assert field.anchor == anchor
            for pushed in rng.choice(free, size=10, replace=False).tolist():
                assert field.after(pushed, moves(pushed)).tolist() == full[moves(pushed)].tolist()


def test_the_leads_looked_up_together_read_what_each_field_reads_alone():
    """LeadLookup's rows equal LeadField.after for each lead, wherever it stands: on its way (the stacked cells
    kept for the next step), pushed off its field's cells (that field searched again), with an empty team."""
    grid = warehouse_map()
    env = Env(random_instance(grid, 40, seed=7, max_steps=100))
    graph = CellGraph.of(env)
    rng = np.random.default_rng(1)
    free = np.nonzero(~grid.obstacles.reshape(-1))[0]

    def moves(cells: list[int]) -> np.ndarray:
        nxt = env.neighbours[cells]
        return np.where(nxt < 0, np.asarray(cells)[:, None], nxt)

    def fields() -> list[LeadField]:
        return [LeadField(graph, int(env.goal_flat[a]), rng.choice(free, size=30, replace=False), 10.0,
                          int(env.flat_positions[a])) for a in range(6)]

    lookup, alone, together = LeadLookup(), fields(), fields()
    for f, g in zip(alone, together):  # the same searches (random blocked cells drawn once per field)
        g.blocked, g.anchor = f.blocked, f.anchor
        g.cells, g.values = g._compute()
    for _ in range(12):
        cells = [f.anchor if rng.random() < 0.5 else int(rng.choice(free)) for f in alone]  # anchors, pushes
        nxt = moves(cells)
        want = np.stack([f.after(c, n) for f, c, n in zip(alone, cells, nxt)])
        got = lookup.after(together, cells, nxt)
        assert np.array_equal(got, want)
    assert lookup.after([], [], np.zeros((0, 5), dtype=np.int64)).shape == (0, 5)


def test_the_compiled_lead_field_settles_the_cells_and_values_of_its_twin(monkeypatch):
    """The sparse A* (no array of the map's size per call) against the twin cut from scipy's field: the same
    cells and the same float64 values, blocked cells listed twice or on the goal and the anchor included."""
    from llmdr.native import MODULE

    if MODULE is None:
        return
    grid = warehouse_map()
    env = Env(random_instance(grid, 30, seed=9, max_steps=100))
    graph = CellGraph.of(env)
    rng = np.random.default_rng(4)
    free = np.nonzero(~grid.obstacles.reshape(-1))[0]
    for block_cost in (0.0, 3.0, 10.0):
        for _ in range(8):
            goal, anchor = (int(c) for c in rng.choice(free, size=2, replace=False))
            blocked = np.concatenate([rng.choice(free, size=80), [goal, anchor]])
            fields = {}
            for impl in ("compiled", "python"):
                if impl == "python":
                    monkeypatch.setenv("LLMDR_LEAD", "python")
                field = LeadField(graph, goal, blocked, block_cost, anchor)
                fields[impl] = (field.cells.tolist(), field.values.tobytes())
                monkeypatch.delenv("LLMDR_LEAD", raising=False)
            assert fields["compiled"] == fields["python"]


def _all_successors(states, table, m, n):
    """The joint search's successors by brute force: every joint action, in joint-action order."""
    out = []
    for s in states.tolist():
        cells = [(s // m**i) % m for i in range(n)]
        for combo in np.ndindex(*([5] * n)):
            nxt = [int(table[c, a]) for c, a in zip(cells, combo)]
            swap = any(nxt[i] == cells[j] and nxt[j] == cells[i] for i in range(n) for j in range(i))
            if min(nxt) >= 0 and len(set(nxt)) == n and not swap:
                out.append((s, sum(c * m**i for i, c in enumerate(nxt))))
    return out


def test_joint_successors_are_every_legal_joint_move_in_order():
    """Two and three agents in a cramped region: the same (parent, child) pairs in the same order."""
    from llmdr.joint import _local_table, _successors, region_cells

    env = Env(random_instance(warehouse_map(), 30, seed=2, max_steps=50))
    for agents in ([0, 1], [3, 4, 5]):
        cells = region_cells(env, agents, 3)
        table = _local_table(env, cells)
        m = len(cells)
        states = np.random.default_rng(1).choice(m ** len(agents), size=40, replace=False)
        src, dst = _successors(states, table, m, len(agents))
        assert list(zip(src.tolist(), dst.tolist())) == _all_successors(states, table, m, len(agents))


def test_a_joint_regions_local_table_is_the_maps_table_read_inside_the_region():
    """Each region cell's neighbour per action as its index in the region, -1 outside it or blocked: the
    map-wide definition, built from the region's cells alone."""
    from llmdr.joint import _local_table, region_cells

    env = Env(random_instance(warehouse_map(), 60, seed=3, max_steps=50))
    for agents, radius in (([0, 1], 3), ([5, 6, 7], 2), ([9], 6)):
        cells = region_cells(env, agents, radius)
        local = np.full(env.num_cells, -1, dtype=np.int64)
        local[cells] = np.arange(len(cells))
        nb = env.neighbours[cells]
        assert _local_table(env, cells).tolist() == np.where(nb >= 0, local[np.maximum(nb, 0)], -1).tolist()


def test_a_joint_region_holds_the_free_cells_within_its_radius_only():
    """Looking at the agents' bounding box only finds the same cells as the whole map's definition."""
    from llmdr.joint import region_cells

    env = Env(random_instance(warehouse_map(), 60, seed=4, max_steps=50))
    h, w = env.grid.shape
    rows, cols = np.divmod(np.arange(h * w), w)
    for agents, radius in (([0, 1], 10), ([5], 2), ([7, 8, 9], 6)):
        pos = env.positions[agents]
        near = (np.abs(rows[:, None] - pos[:, 0]) + np.abs(cols[:, None] - pos[:, 1]) <= radius).any(axis=1)
        mask = near & ~env.grid.obstacles.reshape(-1)
        mask[np.delete(env.flat_positions, agents)] = False
        assert region_cells(env, agents, radius).tolist() == np.nonzero(mask)[0].tolist()


def test_the_joint_search_stops_at_its_budget_of_reached_states():
    """Two agents that must pass each other in a corridor with a bay: the plan needs several levels;
    a budget of one state ends the search after its first level (a one-step plan at most)."""
    from llmdr import Grid, make_instance
    from llmdr.joint import joint_plan

    grid = Grid.from_rows(["......", "@@.@@@"])
    env = Env(make_instance(grid, [[0, 1], [0, 3]], [[0, 5], [0, 0]], max_steps=30))
    full = joint_plan(env, [0, 1])
    short = joint_plan(env, [0, 1], budget=1)
    assert full is not None and len(full) > 1
    assert short is None or len(short) == 1


def _groups_by_union_find(window, deadlocked):
    """The rule engine's grouping written out pair by pair (the definition)."""
    pos = window.positions[:, -1]
    close = np.abs(pos[:, None, :] - pos[None, :, :]).sum(axis=2) <= 2
    dl = np.nonzero(deadlocked)[0].tolist()
    label = {i: i for i in dl}
    changed = True
    while changed:
        changed = False
        for a in dl:
            for b in dl:
                if close[a, b] and label[b] < label[a]:
                    label[a], changed = label[b], True
    groups = {}
    for i in dl:
        groups.setdefault(label[i], []).append(i)
    taken = set()
    for members in groups.values():
        extra = [int(j) for j in np.nonzero(window.arrived[:, -1])[0] if j not in taken and close[j, members].any()]
        taken.update(extra)
        members.extend(extra)
    return [sorted(m) for m in groups.values()]


def test_rule_engine_vector_passes_match_their_definitions():
    """Candidates (pairwise and count-grid paths), revisits and groups on crowded random windows."""
    from llmdr import build_window, rollout
    from llmdr.detection import candidate_agents, deadlocked_mask, group_agents, near_any, revisit_mask, revisits
    from llmdr.policies import GreedyPolicy

    rng = np.random.default_rng(3)
    cells, centres = rng.integers(0, 60, size=(400, 2)), rng.integers(0, 60, size=(300, 2))
    pairwise = (np.abs(cells[:, None] - centres[None]).max(axis=2) <= 4).any(axis=1)
    assert near_any(cells, centres, 4).tolist() == pairwise.tolist()  # count-grid path (400 x 300 > 60 x 60)
    few = (np.abs(cells[:5, None] - centres[None, :5]).max(axis=2) <= 4).any(axis=1)
    assert near_any(cells[:5], centres[:5], 4).tolist() == few.tolist()  # pairwise path
    env = Env(random_instance(warehouse_map(), 400, seed=1, max_steps=60))
    for _ in range(3):
        plan = rollout(env, GreedyPolicy(noise=0.3, seed=1), 4)
        window = build_window(plan, env.goals, 4)
        assert window.num_candidates > 0
        assert revisit_mask(window.positions).tolist() == [revisits(p) for p in window.positions]
        off = ~plan.at_goal.all(axis=0)
        near = (np.abs(plan.positions[0][:, None] - plan.positions[0][None, off]).max(axis=2) <= 4).any(axis=1)
        assert candidate_agents(plan).tolist() == np.nonzero(off | near)[0].tolist()
        stuck = deadlocked_mask(window) | (rng.random(window.num_candidates) < 0.3)
        stuck &= ~window.arrived[:, -1]
        assert group_agents(window, stuck) == _groups_by_union_find(window, stuck)


class _LoggingPolicy:
    """Greedy moves; its hidden state counts the calls; every call is logged with its state."""

    name = "logging"

    def __init__(self):
        from llmdr.policies import GreedyPolicy

        self.inner, self.calls, self.log = GreedyPolicy(), 0, []

    def reset(self, instance):
        self.calls, self.log = 0, []

    def action_probs(self, env):
        self.log.append((env.step_count, env.positions.tobytes(), self.calls))
        self.calls += 1
        return self.inner.action_probs(env)

    def get_state(self):
        return self.calls

    def set_state(self, state):
        self.calls = state


def test_a_resolution_does_not_ask_the_policy_again_about_the_state_the_look_ahead_started_from():
    """The pocket corridor deadlocks: each state (with the policy's hidden state) is asked about once.

    Without ``pace``: with it the lead's first resolution step here equals the policy's own move, so the
    next state is one the discarded look-ahead had also asked about (a new question, not a repeat)."""
    from llmdr import Grid, RunConfig, make_instance, run_episode, validate_paths

    inst = make_instance(Grid.from_rows([".......", "@@@.@@@"]), [[0, 0], [0, 6]], [[0, 6], [0, 0]], max_steps=64)
    policy = _LoggingPolicy()
    episode = run_episode(inst, RunConfig(method="llmdr", pace=False), policy=policy)
    t = episode.trajectory
    validate_paths(inst.grid, inst.starts, inst.goals, t.paths, t.success, t.steps)
    assert episode.result.success and episode.result.deadlocks >= 1
    assert len(set(policy.log)) == len(policy.log)


def test_a_resolution_runs_at_most_joint_tries_joint_searches():
    """Twelve recurring two-agent knots at once: eight go to the joint search, the others to a leader."""
    from llmdr import DeadlockGroup, StrategizedPibt, Strategy
    from llmdr.strategies import JOINT_TRIES

    env = Env(random_instance(warehouse_map(), 200, seed=8, max_steps=50))
    groups = [DeadlockGroup((2 * i, 2 * i + 1), Strategy.RADIATION) for i in range(12)]
    resolver = StrategizedPibt(complete=False)
    for _ in range(3):  # seen, strike 1 (leader), strike 2 (joint searches)
        resolver.start(env, groups)
    tried = [n for n in resolver.start_notes().get("knots", []) if n["planner"] == "joint"]
    assert len(tried) == JOINT_TRIES == 8


def test_no_joint_plan_for_agents_already_on_their_nearest_region_cells(monkeypatch):
    """Two agents on their goals, one of them boxed in: nothing can improve, so no plan and no search."""
    import llmdr.joint as joint
    from llmdr import Grid, make_instance
    from llmdr.joint import joint_plan

    monkeypatch.setattr(joint, "_search", lambda *a: (_ for _ in ()).throw(AssertionError("searched")))
    env = Env(make_instance(Grid.from_rows(["....", ".@@."]), [[0, 0], [1, 0]], [[0, 0], [1, 0]], max_steps=10))
    assert joint_plan(env, [0, 1]) is None


def test_component_labels_equal_scipys_components():
    """Minimum-label propagation gives scipy's partition, each labelled by its smallest member."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    from llmdr.detection import component_labels

    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 30, 120):
        for density in (0.0, 0.02, 0.1, 0.5):
            adj = rng.random((n, n)) < density
            adj = adj | adj.T | np.eye(n, dtype=bool)
            labels = component_labels(adj)
            _, ref = connected_components(csr_matrix(adj), directed=False)
            smallest = {int(lab): int(np.flatnonzero(ref == lab).min()) for lab in np.unique(ref)}
            assert labels.tolist() == [smallest[int(lab)] for lab in ref]
    path = np.eye(64, dtype=bool) | np.eye(64, k=1, dtype=bool) | np.eye(64, k=-1, dtype=bool)  # one long chain
    assert component_labels(path[::-1, ::-1]).tolist() == [0] * 64
