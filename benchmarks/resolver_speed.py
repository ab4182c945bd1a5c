"""Resolver speed: ms per executed step of the base policy alone and of LLMDR (rules), and their ratio.

Issue 12's target: LLMDR (rules) per executed step <= 1.5x the base policy alone at 64, 256 and
512 agents on the warehouse map and 1,024 agents on a generated 256x256 random map (density
0.2), with LLMDR's SR >= 95 % on the generated instances of each size.

Run: ``python benchmarks/resolver_speed.py [--instances 10] [--sizes warehouse:64,random256:1024]``. With
``--policy dcc --target 1.25`` it judges llmdr's own DCC weights (a DCC-size network, whose forward is the limit)
against the bound for such a network.

Only the step loop is timed (``Method.run``): the environment, the policy's episode set-up and
the distance fields are built before the clock starts, the same way for both methods. Every
trajectory is checked with the validator. Columns: ms per executed step (mean over the
instances' summed time / summed steps), the ratio LLMDR / base, policy calls per executed step
(LLMDR looks ahead and rolls back), SR and mean EL of each method, and the ratio's floor: LLMDR's
time in the policy alone (its calls, on the states LLMDR's episodes reach) over the base's whole
step, what the ratio would be if the loop and the resolver cost nothing; and, as a diagnostic beside the target,
the base's ms per step over only as many steps as LLMDR's episode of the same instance took (its team still on
the move: a base team that jams costs little per step, its agents' windows repeat and come from the memo).

Two more diagnostics normalise for the work done rather than the steps taken: agent moves per executed step
(an agent that changes cell) of each method, and LLMDR's ratio per agent move and per episode (summed seconds over
the same instances). The learned policy's cost follows its agents' moves, not the steps: a window is evaluated
once per episode (the memo), and an agent that moves sees new ones. LLMDR finishes in fewer steps than the base
with as many moves, so its moves, and its network's work, come packed into fewer steps. The last column counts
that work: the windows the network evaluated per episode (the memo's misses), base / LLMDR.

Three more split the floor. ``rolled back`` is the share of LLMDR's policy seconds spent on look-ahead states that a
detected deadlock rolled back (the look-ahead is the method's: Section IV detects on a roll-out of the base policy
and resolves from the state before it), and ``floor kept`` is the floor without them: a lower bound of the floor
of a loop that rolled nothing back, since a window first evaluated on a rolled-back state and seen again on an
executed one comes from the memo there. ``net ratio`` is LLMDR's
network seconds per executed step over the base's: the limit the ratio tends to as everything else (observations,
loop, resolver) gets cheaper in both. The network evaluates each window once per episode, so its seconds per step
are about its windows per episode over EL: the net ratio is about base EL / LLMDR EL times the rows ratio, and the
shorter LLMDR's episodes are than the base's, the higher it is.

``--limits 0.5,1,2,4`` also times the base policy on the same instances with their step limits scaled by those
factors, and prints LLMDR's ratio to each (LLMDR's own episodes unchanged; a factor of 1 is the base's own
timing above). Where the base's team jams, its steps
get cheaper the longer it stands, so the per-step ratio to it grows with the step limit: there it measures the limit
as much as LLMDR.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from llmdr import Env, RunConfig, make_policy, random_instance, random_map, validate_paths, warehouse_map
from llmdr.grid import Grid
from llmdr.instance import Instance
from llmdr.policies import CheckedPolicy, Policy, apply_seed, skip_step
from llmdr.recording import Recorder
from llmdr.registry import make_method
from llmdr.types import FloatArray

SIZES = (("warehouse", 64), ("warehouse", 256), ("warehouse", 512), ("random256", 1024))
TARGET_RATIO = 1.5
DCC_TARGET = 1.25  # the brief's bound with a DCC-size network, whose forward is the step's cost
TARGET_SR = 95.0


class RowCount:
    """A local policy's backend (its network), counting the windows it evaluates (the memo's misses) and the
    seconds it takes."""

    def __init__(self, backend: Any) -> None:
        self.backend, self.rows, self.seconds = backend, 0, 0.0

    def __call__(self, obs: Any) -> Any:
        self.rows += len(obs)
        t0 = time.perf_counter()
        try:
            return self.backend(obs)
        finally:
            self.seconds += time.perf_counter() - t0


def count_rows(policy: Policy) -> RowCount | None:
    """Count the rows of ``policy``'s network (a local policy's ``backend``); ``None`` for a policy without one."""
    backend = getattr(policy, "backend", None)
    if not callable(backend):
        return None
    counter = RowCount(backend)
    policy.backend = counter  # type: ignore[attr-defined]
    return counter


class CountingPolicy:
    """A policy that counts its calls and their seconds (everything else passed through).

    It also tells the seconds of the calls whose states were rolled back (:attr:`rolled_back`): a call at step
    ``s`` is asked of the state after ``s`` executed or simulated steps, so a call at a step no later than an
    earlier call's means the episode went back in time (LLMDR restores its snapshot when a look-ahead shows a
    deadlock), and every earlier call at that step or later was asked of a state that was never executed."""

    def __init__(self, policy: Policy) -> None:
        self.policy, self.name, self.calls, self.seconds = policy, policy.name, 0, 0.0
        self.rolled_back = 0.0
        self._asked: list[tuple[int, float]] = []  # (step, seconds) of the calls not rolled back, in order

    def reset(self, instance: Instance) -> None:
        self.policy.reset(instance)

    def action_probs(self, env: Env) -> FloatArray:
        self.calls += 1
        step = env.step_count
        while self._asked and self._asked[-1][0] >= step:
            self.rolled_back += self._asked.pop()[1]
        t0 = time.perf_counter()
        try:
            return self.policy.action_probs(env)
        finally:
            spent = time.perf_counter() - t0
            self.seconds += spent
            self._asked.append((step, spent))

    def skip(self, env: Env) -> bool:
        return skip_step(self.policy, env)  # a step it is not asked for is not a call

    def get_state(self) -> Any:
        return self.policy.get_state()

    def set_state(self, state: Any) -> None:
        self.policy.set_state(state)


@dataclass
class Tally:
    """Summed figures of one method on one size."""

    seconds: float = 0.0
    steps: int = 0
    calls: int = 0
    policy_seconds: float = 0.0
    solved: int = 0
    episodes: int = 0
    moves: int = 0
    rows: int = 0
    net_seconds: float = 0.0
    rolled_back: float = 0.0

    last_steps: int = 0

    def add(self, timing: EpisodeTiming) -> None:
        self.last_steps = timing.steps
        self.seconds += timing.seconds
        self.steps += timing.steps
        self.calls += timing.calls
        self.policy_seconds += timing.policy_seconds
        self.solved += int(timing.success)
        self.episodes += 1
        self.moves += timing.moves
        self.rows += timing.rows
        self.net_seconds += timing.net_seconds
        self.rolled_back += timing.rolled_back

    def per_step(self, amount: float) -> float:
        """``amount`` (seconds, calls, moves) per executed step of these episodes."""
        return amount / max(self.steps, 1)

    @property
    def ms_per_step(self) -> float:
        return 1e3 * self.per_step(self.seconds)

    @property
    def moves_per_step(self) -> float:
        return self.per_step(self.moves)

    @property
    def us_per_move(self) -> float:
        return 1e6 * self.seconds / max(self.moves, 1)


@dataclass(frozen=True)
class EpisodeTiming:
    """One validated episode's step loop: seconds, executed steps, policy calls and seconds in them, success and
    agent moves (an agent changing cell, summed over the steps)."""

    seconds: float
    steps: int
    calls: int
    policy_seconds: float
    success: bool
    moves: int
    rows: int = 0  # windows the network evaluated (a local policy's; 0 for another)
    net_seconds: float = 0.0  # the seconds the network took evaluating them
    rolled_back: float = 0.0  # policy seconds in calls whose states were rolled back (CountingPolicy.rolled_back)


def make_grid(kind: str) -> Grid:
    if kind == "warehouse":
        return warehouse_map()
    if kind == "random256":
        return random_map(256, 256, 0.2, seed=0)
    raise SystemExit(f"unknown map {kind!r}: warehouse or random256")


def timed_episode(inst: Instance, method_name: str, policy: Policy, seed: int,
                  max_steps: int | None = None, policy_spec: str = "learned") -> EpisodeTiming:
    """The step loop of one validated episode (of at most ``max_steps`` steps; default the instance's)."""
    config = RunConfig(method=method_name, policy=policy_spec, detector="rules", seed=seed)  # the spec ``policy`` was made from
    method = make_method(config)
    env = Env(inst)
    env.distances.of(env.positions)  # the fields an episode needs, computed before the clock starts
    apply_seed(policy, seed)
    counting = CountingPolicy(policy)
    checked = CheckedPolicy(counting)
    checked.reset(inst)
    rec = Recorder(env.positions)
    counter = getattr(policy, "backend", None)
    rows_before, net_before = (counter.rows, counter.seconds) if isinstance(counter, RowCount) else (0, 0.0)
    t0 = time.perf_counter()
    method.run(env, checked, rec, max_steps or inst.max_steps)
    seconds = time.perf_counter() - t0
    paths = rec.paths()
    steps = paths.shape[1] - 1
    validate_paths(inst.grid, inst.starts, inst.goals, paths.tolist(), env.done(), steps)
    moves = int(np.any(paths[:, 1:] != paths[:, :-1], axis=-1).sum())
    rows, net = (counter.rows - rows_before, counter.seconds - net_before) if isinstance(counter, RowCount) else (0, 0.0)
    return EpisodeTiming(seconds, steps, counting.calls, counting.seconds, env.done(), moves, rows, net,
                         counting.rolled_back)


def measure(kind: str, agents: int, instances: int, policy_spec: str, factors: Sequence[float] = ()) -> dict[str, Any]:
    """Both methods on ``instances`` generated instances of one size; with ``factors``, the base policy also with
    the instances' step limits scaled by each (``row["limits"]``, see :func:`limit_entry`)."""
    grid = make_grid(kind)
    policy = make_policy(policy_spec)
    count_rows(policy)
    tallies = {"base": Tally(), "llmdr": Tally()}
    early = Tally()  # the base policy over as many steps as LLMDR's episode took (its team still moving)
    timed_episode(random_instance(grid, agents, seed=999), "base", policy, 0, 8, policy_spec)  # untimed: first runs
    drawn = [random_instance(grid, agents, seed=1000 + i) for i in range(instances)]
    for i, inst in enumerate(drawn):
        for method_name, tally in tallies.items():
            tally.add(timed_episode(inst, method_name, policy, i, policy_spec=policy_spec))
        early.add(timed_episode(inst, "base", policy, i, tallies["llmdr"].last_steps, policy_spec))
    base, llmdr = tallies["base"], tallies["llmdr"]
    row: dict[str, Any] = {"map": kind, "agents": agents, "instances": instances,
           "base_ms": base.ms_per_step, "llmdr_ms": llmdr.ms_per_step,
           "ratio": llmdr.ms_per_step / base.ms_per_step,
           "base_early_ms": early.ms_per_step, "early_ratio": llmdr.ms_per_step / early.ms_per_step,
           "floor": 1e3 * llmdr.per_step(llmdr.policy_seconds) / base.ms_per_step,
           "floor_kept": 1e3 * llmdr.per_step(llmdr.policy_seconds - llmdr.rolled_back) / base.ms_per_step,
           "rolled_back_share": llmdr.rolled_back / max(llmdr.policy_seconds, 1e-12),
           "net_ratio": llmdr.per_step(llmdr.net_seconds) / base.per_step(base.net_seconds) if base.net_seconds > 0 else None,
           "base_calls": base.per_step(base.calls), "llmdr_calls": llmdr.per_step(llmdr.calls),
           "base_moves": base.moves_per_step, "llmdr_moves": llmdr.moves_per_step,
           "move_ratio": llmdr.us_per_move / base.us_per_move, "episode_ratio": llmdr.seconds / base.seconds,
           "base_rows": base.rows / instances, "llmdr_rows": llmdr.rows / instances,
           "base_sr": 100.0 * base.solved / instances, "llmdr_sr": 100.0 * llmdr.solved / instances,
           "base_el": base.steps / instances, "llmdr_el": llmdr.steps / instances}
    if factors:
        swept: list[dict[str, Any]] = []
        for factor in factors:
            limits = [max(1, round(factor * inst.max_steps)) for inst in drawn]
            tally = base
            if factor != 1:  # the instances' own limits: the base episodes timed above
                tally = Tally()
                for i, (inst, limit) in enumerate(zip(drawn, limits)):
                    tally.add(timed_episode(inst, "base", policy, i, limit, policy_spec))
            swept.append(limit_entry(factor, limits[-1], tally, llmdr.ms_per_step))
        row["limits"] = swept
    return row


def limit_entry(factor: float, limit: int, base: Tally, llmdr_ms: float) -> dict[str, Any]:
    """The base policy's ms per executed step and SR with the step limits scaled by ``factor`` (``limit``: the last
    instance's), and LLMDR's ms per step (``llmdr_ms``, its own episodes) over it: where the base's team jams, its
    steps get cheaper the longer it stands (its windows come from the memo), so that ratio moves with the limit."""
    return {"factor": factor, "limit": limit, "base_ms": base.ms_per_step,
            "base_sr": 100.0 * base.solved / max(base.episodes, 1), "ratio": llmdr_ms / base.ms_per_step}


def rows_text(row: dict[str, Any]) -> str:
    """``base / LLMDR`` network rows per episode, ``-`` when the policy has no local network."""
    if not row["base_rows"]:
        return "-"
    return f"{row['base_rows']:.0f}/{row['llmdr_rows']:.0f}"


def ratio_text(value: float | None) -> str:
    """A ratio to two decimals, ``-`` where there is none (a policy without a local network)."""
    return "-" if value is None else f"{value:.2f}"


def parse_factors(text: str) -> list[float]:
    """``--limits``: comma-separated positive factors."""
    try:
        factors = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise SystemExit(f"--limits: expected numbers like 0.5,1,2, got {text!r}") from None
    if not factors or any(f <= 0 for f in factors):
        raise SystemExit(f"--limits: expected positive factors, got {text!r}")
    return factors


def parse_sizes(text: str | None) -> list[tuple[str, int]]:
    if not text:
        return list(SIZES)
    out = []
    for part in text.split(","):
        kind, _, n = part.partition(":")
        if not n.isdigit():
            raise SystemExit(f"--sizes: expected MAP:AGENTS, got {part!r}")
        out.append((kind, int(n)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--instances", type=int, default=10, help="generated instances per size (default 10)")
    parser.add_argument("--sizes", default=None, help="e.g. warehouse:64,warehouse:256,random256:1024 (default: all four)")
    parser.add_argument("--policy", default="learned", help="base policy spec (default: the shipped model)")
    parser.add_argument("--json", default=None, help="write the rows here")
    parser.add_argument("--limits", default=None,
                        help="also time the base policy with the step limit scaled by these factors, e.g. 0.5,1,2,4 "
                             "(LLMDR's ratio to each: where the base jams, the ratio moves with the limit)")
    parser.add_argument("--target", type=float, default=TARGET_RATIO,
                        help=f"the ratio to judge (default {TARGET_RATIO}; {DCC_TARGET} for a DCC-size network, --policy dcc)")
    args = parser.parse_args()
    print(f"policy {args.policy}; target: LLMDR ms/step <= {args.target:g}x base, LLMDR SR >= {TARGET_SR:.0f}% "
          f"({args.instances} generated instances per size; step loop only, set-up excluded)")
    print("floor: LLMDR's seconds in the policy per executed step / the base's ms per step (the ratio with a free resolver)")
    print("early: the base policy's ms per step over as many steps as LLMDR's episode of the instance took, and LLMDR's "
          "ratio to it (a diagnostic: the target is the ratio to the base's whole episodes, whose jammed teams' "
          "steps are cheap)")
    print("moves: agent moves per executed step (base / LLMDR); per move, per episode: LLMDR's ratio to the base per "
          "agent move and per episode, summed over the same instances (diagnostics: the policy's cost follows the moves)")
    print("net rows/episode: windows the network evaluated per episode, base / LLMDR (the memo's misses; '-' for a "
          "policy without a local network)")
    print("rolled back: the share of LLMDR's policy seconds spent on look-ahead states a detected deadlock rolled back; "
          "floor kept: the floor without them (a lower bound of the floor with no roll-back: windows first seen on "
          "such states come from the memo when they recur on executed ones)")
    print("net ratio: LLMDR's network seconds per executed step / the base's (the ratio's limit if everything but the "
          "network cost nothing in both; about base EL / LLMDR EL x the rows ratio)")
    head = (f"{'map':<10} {'agents':>6} {'base ms/step':>12} {'LLMDR ms/step':>13} {'ratio':>6} {'ok':>3} "
            f"{'floor':>5} {'calls/step':>10} {'base SR':>7} {'LLMDR SR':>8} {'base EL':>7} {'LLMDR EL':>8} "
            f"{'early ms':>8} {'early ratio':>11} {'moves':>11} {'per move':>8} {'per episode':>11} {'net rows/episode':>17} "
            f"{'rolled back':>11} {'floor kept':>10} {'net ratio':>9}")
    print(head)
    rows = []
    for kind, agents in parse_sizes(args.sizes):
        r = measure(kind, agents, args.instances, args.policy, parse_factors(args.limits) if args.limits else ())
        rows.append(r)
        ok = "yes" if r["ratio"] <= args.target and r["llmdr_sr"] >= TARGET_SR else "no"
        print(f"{kind:<10} {agents:>6} {r['base_ms']:>12.2f} {r['llmdr_ms']:>13.2f} {r['ratio']:>6.2f} {ok:>3} "
              f"{r['floor']:>5.2f} {r['llmdr_calls']:>10.2f} {r['base_sr']:>6.0f}% {r['llmdr_sr']:>7.0f}% "
              f"{r['base_el']:>7.1f} {r['llmdr_el']:>8.1f} {r['base_early_ms']:>8.2f} {r['early_ratio']:>11.2f} "
              f"{r['base_moves']:>5.1f}/{r['llmdr_moves']:<5.1f} {r['move_ratio']:>8.2f} {r['episode_ratio']:>11.2f} "
              f"{rows_text(r):>17} {100 * r['rolled_back_share']:>10.0f}% {r['floor_kept']:>10.2f} "
              f"{ratio_text(r['net_ratio']):>9}", flush=True)
        if "limits" in r:
            print("           step limit: " + "; ".join(
                f"x{e['factor']:g} ({e['limit']}): base {e['base_ms']:.2f} ms/step, SR {e['base_sr']:.0f}%, "
                f"ratio {e['ratio']:.2f}" for e in r["limits"]), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
