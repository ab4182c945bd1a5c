"""Executed steps per second: llmdr's learned policy with LLMDR against the DCC forward that dominates the authors' harness.

The paper's harness steps a DCC network (torch) once per executed step for the whole team.
This script measures, in one process and on the same generated instances (the 64-agent
warehouse, ``warehouse-10-20-10-2-1``, seeds 100, 101, ...; the same draw as
``benchmarks/core_speed.py``'s episode timing):

* **DCC forward**: the published DCC architecture (:class:`llmdr.learned.dcc.DccNet` at its
  default, published sizes, selective decision-causal communication on) with *random
  weights* (``torch.manual_seed(0)``; weights do not change the cost, only where the agents
  go), ``torch.set_num_threads(1)``, driving the team greedily for ``--dcc-steps`` steps per
  instance. Only ``team_step`` (the network's forward, under ``torch.no_grad``) is timed, not
  the observation, the environment or anything else of a harness: a lower bound on the
  authors' cost per step, so the ratio below is conservative.
* **llmdr**: a whole ``run_episode`` with ``method=llmdr``, the shipped ``learned`` policy
  (ONNX) and the rule detector, as ``llmdr run`` does it: set-up (distance fields, the
  policy's reset), observation, inference, detection, resolution and the look-ahead all
  included, divided by the executed steps (the episode's length).

It prints both as executed steps per second and their ratio
(``llmdr steps/s / DCC forwards/s``), plus the base policy alone and the DCC's whole
episodes (observation, environment and set-up around the forward) for reference. The
machine's load moves both sides alike (they alternate instance by instance), so the ratio
is steadier than either figure.

    python benchmarks/dcc_ratio.py                     # 5 instances
    python benchmarks/dcc_ratio.py --instances 10 --dcc-steps 128 --json results/dcc_ratio.json

Needs the ``torch`` extra (``pip install 'llmdr[torch]'``).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from llmdr import RunConfig, make_policy, random_instance, run_episode, warehouse_map
from llmdr.instance import Instance

AGENTS = 64
FIRST_SEED = 100
TARGET = 20.0  # issue 12: >= 20x the DCC-forward harness in executed steps per second


class Timed:
    """A callable that adds up the wall time of every call to ``fn``."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.seconds = 0.0
        self.calls = 0

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out


def dcc_policy() -> tuple[Any, Timed]:
    """A DCC team policy at the published sizes with random weights, one torch thread, its forward timed."""
    import torch

    from llmdr.learned.dcc import DccNet
    from llmdr.learned.torch_policy import TeamPolicy

    torch.manual_seed(0)
    policy = TeamPolicy(DccNet(), "dcc (random weights)", threads=1)
    timed = Timed(policy.net.team_step)
    policy.net.team_step = timed  # type: ignore[method-assign]
    return policy, timed


def instances(count: int) -> list[Instance]:
    """The 64-agent warehouse instances, seeds 100, 101, ... (step limit 512)."""
    grid = warehouse_map()
    return [random_instance(grid, AGENTS, seed=FIRST_SEED + i, max_steps=512) for i in range(count)]


def llmdr_episode(inst: Instance, method: str, policy: Any) -> tuple[float, int, bool]:
    """Wall seconds, executed steps and success of one ``run_episode`` with the learned policy."""
    t0 = time.perf_counter()
    result = run_episode(inst, RunConfig(method=method, policy="learned", detector="rules"), policy=policy).result
    return time.perf_counter() - t0, result.steps, result.success


def measure(count: int, dcc_steps: int) -> dict[str, Any]:
    """Both sides on ``count`` instances, alternating instance by instance."""
    dcc, timed = dcc_policy()
    learned = make_policy("learned")
    totals = {m: [0.0, 0, 0] for m in ("llmdr", "base")}
    dcc_wall = 0.0
    pairs: list[float] = []  # per instance: llmdr (LLMDR) steps/s over that instance's DCC forwards/s
    for inst in instances(count):
        seconds, calls = timed.seconds, timed.calls
        t0 = time.perf_counter()
        with warnings.catch_warnings():  # a DCC run shorter than the lower bound cannot succeed: it is only timed
            warnings.simplefilter("ignore", UserWarning)
            run_episode(inst, RunConfig(method="base", policy="dcc", max_steps=dcc_steps), policy=dcc)
        dcc_wall += time.perf_counter() - t0
        for method, acc in totals.items():
            wall, steps, ok = llmdr_episode(inst, method, learned)
            acc[0], acc[1], acc[2] = acc[0] + wall, acc[1] + steps, acc[2] + ok
            if method == "llmdr":
                pairs.append((steps / wall) / ((timed.calls - calls) / (timed.seconds - seconds)))
    dcc_rate = timed.calls / timed.seconds
    rates = {m: acc[1] / acc[0] for m, acc in totals.items()}
    return {
        "instances": count, "agents": AGENTS, "dcc_forwards": timed.calls, "dcc_ms_per_forward": 1e3 / dcc_rate,
        "dcc_forwards_per_s": dcc_rate, "dcc_episode_ms_per_step": 1e3 * dcc_wall / timed.calls,
        **{f"{m}_steps_per_s": r for m, r in rates.items()},
        **{f"{m}_ms_per_step": 1e3 / r for m, r in rates.items()},
        **{f"{m}_sr": 100.0 * acc[2] / count for m, acc in totals.items()},
        "ratio_llmdr": rates["llmdr"] / dcc_rate, "ratio_base": rates["base"] / dcc_rate,
        "ratio_llmdr_per_instance": pairs,
    }


def report(m: dict[str, Any]) -> str:
    """The figures as Markdown."""
    return "\n".join([
        f"## llmdr vs the DCC forward: {m['agents']}-agent warehouse, {m['instances']} generated instances, one process",
        "",
        "| side | ms per executed step | executed steps/s | x DCC forward |",
        "|---|---:|---:|---:|",
        f"| DCC forward (torch, 1 thread, random weights; {m['dcc_forwards']} forwards) | {m['dcc_ms_per_forward']:.2f} "
        f"| {m['dcc_forwards_per_s']:.1f} | 1.0 |",
        f"| (DCC whole episodes: observation, forward, environment, set-up) | {m['dcc_episode_ms_per_step']:.2f} "
        f"| {1e3 / m['dcc_episode_ms_per_step']:.1f} | - |",
        f"| llmdr: learned + LLMDR (rules), whole episodes (SR {m['llmdr_sr']:.0f} %) | {m['llmdr_ms_per_step']:.2f} "
        f"| {m['llmdr_steps_per_s']:.1f} | **{m['ratio_llmdr']:.1f}** |",
        f"| llmdr: learned alone, whole episodes (SR {m['base_sr']:.0f} %) | {m['base_ms_per_step']:.2f} "
        f"| {m['base_steps_per_s']:.1f} | {m['ratio_base']:.1f} |",
        "",
        f"Per instance, in order (each LLMDR episode against its instance's DCC forwards; the first also pays the "
        f"process's one-time costs, e.g. the first ONNX run): {', '.join(f'{r:.1f}' for r in m['ratio_llmdr_per_instance'])}x.",
        "",
        f"Target (issue 12): llmdr with LLMDR >= {TARGET:.0f}x the DCC forward: {m['ratio_llmdr']:.1f}x, "
        f"{'met' if m['ratio_llmdr'] >= TARGET else 'not met'}.",
    ])


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--instances", type=int, default=5, help="generated 64-agent warehouse instances (default 5)")
    ap.add_argument("--dcc-steps", type=int, default=64, help="DCC steps per instance (default 64)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    a = ap.parse_args(argv)
    m = measure(a.instances, a.dcc_steps)
    print(report(m))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(m, indent=1))


if __name__ == "__main__":
    main()
