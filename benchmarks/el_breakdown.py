"""Where EL is lost: each agent's delay against its shortest path, split by what decided each step.

For each episode of the learned policy with LLMDR (``--method``, default ``base+llmdr``: rule
engine, DWL 4, EPL 16) on the sets of ``benchmarks/solvers.py``:

* an agent's *delay* is its arrival step (the step after which it stays on its goal; ``T`` for
  an agent that never settles) minus its shortest-path length, plus its distance left at ``T``;
* each step up to its arrival costs ``1 - (d_before - d_after)`` (0 for a step towards the goal,
  1 for a wait, 2 for a step away), and these costs sum to the delay exactly; each cost goes to
  what decided that step (``Episode.deciders``): a base-policy step (``policy wait`` off the
  goal, ``policy at goal``: a wait on the goal the agent leaves later, or ``policy detour``; also
  free agents during a resolution), a ``lead``, ``radiation`` or
  ``yield wait`` role of strategized PIBT, or a ``knot plan`` (joint search / LaCAM moves);
* the makespan gap EL - LB is the delay of the agent that arrives last minus its *slack* (LB minus
  its own shortest path); its split is shown in the second table.

Every trajectory is checked with :func:`llmdr.validate_trajectory`.

    python benchmarks/el_breakdown.py --limit 10 --workers 2
    python benchmarks/el_breakdown.py --limit 25 --sets den312d_64agents warehouse_64agents
"""

from __future__ import annotations

import argparse
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from solvers import default_sets, load_set, method_configs  # benchmarks/ is the script's folder

from llmdr import Instance, run_episode, validate_trajectory
from llmdr.distances import DistanceTable
from llmdr.types import DECIDERS, IntArray

CATEGORIES = ("policy wait", "policy at goal", "policy detour", "lead", "radiation", "yield wait", "knot plan", "solver")
DECIDER_CATEGORY = {"lead": "lead", "radiate": "radiation", "yield": "yield wait", "planned": "knot plan",
                    "solver": "solver"}


def step_costs(paths: IntArray, instance: Instance) -> tuple[IntArray, IntArray]:
    """``(N, T)`` cost of each agent's step ``t`` (1..T), ``1 - (d[t-1] - d[t])`` in {0, 1, 2},
    and ``(N, T)`` its distance to the goal before the step, ``d[t-1]``.

    Args:
        paths: ``(N, T + 1, 2)`` positions.
        instance: the problem (its map and goals).
    """
    table = DistanceTable(instance.grid, instance.goals)
    d = np.stack([table.of(paths[:, t]) for t in range(paths.shape[1])], axis=1)  # (N, T+1)
    return 1 - (d[:, :-1] - d[:, 1:]), d[:, :-1]


def arrivals(paths: IntArray, goals: IntArray) -> IntArray:
    """``(N,)`` step after which each agent stays on its goal (``T`` if it is off it at ``T``)."""
    off = (paths != goals[:, None, :]).any(axis=2)  # (N, T+1)
    t1 = off.shape[1]
    last_off = np.where(off.any(axis=1), t1 - 1 - np.argmax(off[:, ::-1], axis=1), -1)
    return np.minimum(last_off + 1, t1 - 1)


def categories(costs: IntArray, before: IntArray, deciders: npt.NDArray[np.int8]) -> npt.NDArray[np.int64]:
    """``(N, T)`` index into :data:`CATEGORIES` of each step's cost (policy steps: wait, at goal or
    detour; ``before``: the distance to the goal before the step)."""
    code_cat = np.array([CATEGORIES.index(DECIDER_CATEGORY.get(name, "policy wait")) for name in DECIDERS])
    cat = code_cat[deciders.astype(np.int64)]
    is_policy = deciders == DECIDERS.index("policy")
    cat = np.where(is_policy & (costs == 1) & (before == 0), CATEGORIES.index("policy at goal"), cat)
    return np.where(is_policy & (costs == 2), CATEGORIES.index("policy detour"), cat)


@dataclass(frozen=True)
class Breakdown:
    """One episode's delays.

    Attributes:
        split: ``(N, len(CATEGORIES))`` delay steps of each agent per category (rows sum to the delays).
        last_split: ``(len(CATEGORIES),)`` the split of the last-arriving agent.
        slack: LB minus the last-arriving agent's shortest path (``EL - LB = last delay - slack``).
    """

    success: bool
    steps: int
    lower_bound: int
    split: IntArray
    last_split: IntArray
    slack: int


def breakdown(instance: Instance, paths: IntArray, deciders: npt.NDArray[np.int8], lower_bound: int) -> Breakdown:
    """Split each agent's delay by who decided its steps (see the module docstring)."""
    (costs, before), arrive = step_costs(paths, instance), arrivals(paths, instance.goals)
    counted = np.arange(1, paths.shape[1])[None, :] <= arrive[:, None]  # (N, T): steps up to arrival
    cats = categories(costs, before, deciders)
    split = np.stack([np.where(counted & (cats == k), costs, 0).sum(axis=1) for k in range(len(CATEGORIES))], axis=1)
    table = DistanceTable(instance.grid, instance.goals)
    d0, d_end = table.of(paths[:, 0]), table.of(paths[:, -1])
    expected = arrive - d0 + d_end  # d_end is 0 for an agent settled on its goal
    if not np.array_equal(split.sum(axis=1), expected):
        raise ValueError(f"{instance.name}: the step costs do not add up to the delays")
    last = int(np.lexsort((-d0, arrive))[-1])  # latest arrival; ties: the longest shortest path
    return Breakdown(bool((paths[:, -1] == instance.goals).all()), int(paths.shape[1]) - 1, lower_bound,
                     split, split[last], lower_bound - int(d0[last]))


def run_one(task: tuple[str, int, int, str | None, str]) -> tuple[str, Breakdown]:
    """Run ``method`` on one instance, validate it, and break its delays down."""
    set_name, index, limit, data, method = task
    inst = load_set(set_name, limit, data)[index]
    episode = run_episode(inst, method_configs("lacam")[method])
    validate_trajectory(episode.trajectory.to_dict())
    if episode.deciders is None:
        raise ValueError(f"{inst.name}: the episode recorded no deciders")
    paths = np.asarray(episode.trajectory.paths, dtype=np.int64)
    return set_name, breakdown(inst, paths, episode.deciders, episode.result.lower_bound)


def delay_line(set_name: str, items: list[Breakdown]) -> str:
    """Mean delay per agent and its split (steps per agent), with SR, EL, LB."""
    split = np.concatenate([b.split for b in items]).astype(np.float64)
    per_agent = split.sum(axis=1).mean()
    parts = " | ".join(f"{v:.2f}" for v in split.mean(axis=0))
    sr = 100 * statistics.mean(b.success for b in items)
    return (f"| {set_name} | {len(items)} | {sr:.0f} | {statistics.mean(b.steps for b in items):.1f} "
            f"| {statistics.mean(b.lower_bound for b in items):.1f} | {per_agent:.2f} | {parts} |")


def gap_line(set_name: str, items: list[Breakdown]) -> str:
    """Mean makespan gap EL - LB and the last-arriving agent's delay split minus its slack."""
    gap = statistics.mean(b.steps - b.lower_bound for b in items)
    last = np.stack([b.last_split for b in items]).astype(np.float64).mean(axis=0)
    parts = " | ".join(f"{v:.1f}" for v in last)
    return f"| {set_name} | {gap:.1f} | {parts} | {statistics.mean(b.slack for b in items):.1f} |"


def tables(results: dict[str, list[Breakdown]], method: str) -> str:
    """Both Markdown tables."""
    cols = " | ".join(CATEGORIES)
    align = "---:|" * len(CATEGORIES)
    head1 = (f"**Mean delay per agent (steps) and where it goes, {method}**\n\n"
             f"| Set | episodes | SR (%) | EL | LB | delay/agent | {cols} |\n|---|---:|---:|---:|---:|---:|{align}")
    head2 = (f"**The makespan gap EL - LB: the last-arriving agent's delay by category, minus its slack**\n\n"
             f"| Set | EL - LB | {cols} | slack |\n|---|---:|{align}---:|")
    body1 = [delay_line(s, items) for s, items in results.items()]
    body2 = [gap_line(s, items) for s, items in results.items()]
    return "\n".join([head1, *body1, "", head2, *body2])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--limit", type=int, default=10, help="instances per set (default 10)")
    parser.add_argument("--sets", nargs="+", default=None, help="set names (default: those of solvers.py)")
    parser.add_argument("--method", default="base+llmdr", choices=["base", "base+llmdr"])
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--data", default=None, help="benchmark data directory (default $LLMDR_DATA)")
    args = parser.parse_args(argv)
    sets = args.sets or default_sets()
    tasks = [(s, i, args.limit, args.data, args.method) for s in sets for i in range(len(load_set(s, args.limit, args.data)))]
    results: dict[str, list[Breakdown]] = {s: [] for s in sets}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for n, (set_name, b) in enumerate(pool.map(run_one, tasks, chunksize=1), 1):
            results[set_name].append(b)
            if n % 20 == 0 or n == len(tasks):
                print(f"  {n}/{len(tasks)} episodes", file=sys.stderr, flush=True)
    print(tables(results, args.method))
    print(f"\n--limit {args.limit}; every one of the {len(tasks)} trajectories passed llmdr.validate_trajectory.")


if __name__ == "__main__":
    main()
