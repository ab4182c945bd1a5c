"""The imitation expert run as a policy: PIBT with its ties in ``Action`` order against PIBT with random ties.

The shipped learned policy imitates PIBT (``llmdr train --expert ...``). This script runs each PIBT expert
itself as the base policy (its move of every agent as the policy's top action; the environment's rules
settle nothing, the moves never collide), alone and with LLMDR (rules, DWL 4, EPL 16: the solvers table's
``base+llmdr``), on the first instances of paper100 sets, and prints SR, EL and the share of agent-steps the
base policy decided. It is what a perfect imitator of each expert would do, and why the shipped policy
imitates ``pibt-random``: a PIBT that always takes the first of two equally short moves circles in maps of
rooms and doors. Every trajectory is validated.

    python benchmarks/expert_ties.py                                  # den312d-64, first 32 instances
    python benchmarks/expert_ties.py --sets den312d_64agents warehouse_64agents --limit 100
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
import solvers

from llmdr import Env, load_instance_set, run_episode, validate_trajectory
from llmdr.instance import Instance
from llmdr.learned.expert import PibtExpert, make_expert, moves_to_actions
from llmdr.types import NUM_ACTIONS, FloatArray

EXPERTS = ("pibt", "pibt-random:0.5", "pibt-random")
METHODS = {label: solvers.method_configs(solvers.DEFAULT_LACAM)[label] for label in ("base", "base+llmdr")}
TOP = 0.96  # the expert's move; the other four actions share the rest, so LLMDR's free agents keep an order


class ExpertPolicy:
    """A PIBT expert as a :class:`llmdr.policies.Policy`: its move of each agent is the top action."""

    def __init__(self, expert: str, seed: int = 0) -> None:
        found = make_expert(expert, seed)
        if not isinstance(found, PibtExpert):
            raise SystemExit(f"{expert}: only the PIBT experts run as a policy here")
        self.expert, self.name = found, expert

    def reset(self, instance: Instance) -> None:
        self.expert.reset(Env(instance))

    def action_probs(self, env: Env) -> FloatArray:
        act = moves_to_actions(env.neighbours, env.flat_positions, self.expert.next_cells(env))
        probs = np.full((env.num_agents, NUM_ACTIONS), (1.0 - TOP) / (NUM_ACTIONS - 1))
        probs[np.arange(env.num_agents), act] = TOP
        return probs

    def get_state(self) -> Any:
        return None if self.expert.priorities is None else self.expert.priorities.get_state()

    def set_state(self, state: Any) -> None:
        if state is not None and self.expert.priorities is not None:
            self.expert.priorities.set_state(state)


def run_one(task: tuple[str, int, str, str, str | None]) -> dict[str, Any]:
    """One episode: (set, instance index, expert, method, data directory) -> its row."""
    set_name, index, expert, method, data = task
    inst = load_instance_set(f"paper100/{set_name}", data=data).instances[index]
    episode = run_episode(inst, METHODS[method], policy=ExpertPolicy(expert))
    validate_trajectory(episode.trajectory.to_dict())
    r = episode.result
    return {"set": set_name, "expert": expert, "method": method, "success": r.success, "steps": r.steps,
            "decisions": r.extra.get("decisions", {})}


def summary(rows: list[dict[str, Any]]) -> str:
    """SR, EL and the base policy's share of the rows' active agent-steps (:func:`solvers.share_fractions`)."""
    shares = solvers.share_fractions(rows)
    share = "    -" if shares is None else f"{100 * shares[0]:5.1f}"
    sr = 100 * sum(r["success"] for r in rows) / len(rows)
    return f"SR {sr:5.1f} %  EL {sum(r['steps'] for r in rows) / len(rows):7.2f}  policy share {share} %"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="+", default=["den312d_64agents"], help="paper100 sets")
    ap.add_argument("--limit", type=int, default=32, help="first instances of each set")
    ap.add_argument("--experts", nargs="+", default=list(EXPERTS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", default=None, help="data directory (default $LLMDR_DATA)")
    args = ap.parse_args(argv)
    tasks = [(s, i, e, m, args.data) for s in args.sets for e in args.experts for m in METHODS for i in range(args.limit)]
    t0 = time.monotonic()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run_one, tasks, chunksize=4))
    print(f"PIBT experts run as the base policy, first {args.limit} instances of each set; every trajectory validated")
    for s in args.sets:
        for e in args.experts:
            for m in METHODS:
                picked = [r for r in rows if r["set"] == s and r["expert"] == e and r["method"] == m]
                print(f"{s:20s} {e:16s} {m:11s} {summary(picked)}")
    print(f"{len(rows)} episodes in {time.monotonic() - t0:.0f} s on {args.workers} worker(s)")


if __name__ == "__main__":
    main()
