"""LLM detection at scale: calls and tokens per detection window in fleet and neighbourhood scope.

The paper's prompt lists every candidate agent (``scope=fleet``), so its tokens grow with the
fleet; ``scope=neighbourhood`` sends one prompt per cluster of stalled agents and their
neighbours, so its tokens grow with the stalled agents. Each size runs LLMDR with
``--detector llm`` against the scripted endpoint (:class:`llmdr.llm.fake_server.FakeServer`, in
this process, answering as the rule engine; tokens are characters / 4, as the server counts
them) in both scopes, on the same instances: the warehouse at 64 and 256 agents and a generated
256x256 random map at 1,024 agents, short episodes (``--max-steps``, default 64; the step limit
is below the lower bound on purpose: only the detection windows matter here).

Printed per size and scope, over every window the detector saw: windows, windows with a call,
calls, prompt and completion tokens per window, stalled agents per window (the rule engine's
suspects), prompt tokens per stalled agent, seconds per episode. Run:
``python benchmarks/llm_scale.py [--sizes 64,256,1024] [--episodes 1] [--prompt paper]``.
Timings on a loaded machine are noisy; the token and call counts are exact for a given seed.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

from llmdr import Instance, RunConfig, random_instance, random_map, run_episode, warehouse_map
from llmdr.detection import Detection, DetectionWindow, deadlocked_mask
from llmdr.llm import LLMDetector, LLMSettings, build_detector
from llmdr.llm.fake_server import FakeServer
from llmdr.llm.scope import SCOPES

SIZES = {64: "warehouse", 256: "warehouse", 1024: "random-256"}
COLUMNS = ("map", "agents", "scope", "windows", "asked", "calls/win", "prompt tok/win", "compl tok/win",
           "stalled/win", "prompt tok/stalled", "s/episode")


class CountingDetector:
    """Passes every window to the LLM detector, counting its candidates and stalled agents."""

    def __init__(self, inner: LLMDetector) -> None:
        self.inner = inner
        self.name = inner.name
        self.spec = inner.spec
        self.stalled = 0
        self.windows = 0

    def detect(self, window: DetectionWindow) -> Detection:
        self.stalled += int(deadlocked_mask(window).sum())
        self.windows += 1
        return self.inner.detect(window)


@dataclass
class Row:
    """One size and scope: totals over its episodes."""

    map: str
    agents: int
    scope: str
    totals: dict[str, float] = field(default_factory=dict)
    stalled: int = 0
    seconds: float = 0.0
    episodes: int = 0

    def cells(self) -> list[str]:
        t = self.totals
        windows = max(1.0, t.get("windows", 0))
        prompt = t.get("prompt_tokens", 0)
        per_stalled = f"{prompt / self.stalled:.0f}" if self.stalled else "-"
        return [self.map, str(self.agents), self.scope, f"{t.get('windows', 0):.0f}",
                f"{t.get('windows', 0) - t.get('gated', 0):.0f}", f"{t.get('llm_calls', 0) / windows:.2f}",
                f"{prompt / windows:.0f}", f"{t.get('completion_tokens', 0) / windows:.0f}",
                f"{self.stalled / windows:.1f}", per_stalled, f"{self.seconds / max(1, self.episodes):.2f}"]


def instances(agents: int, episodes: int, max_steps: int) -> list[Instance]:
    """The size's instances: the warehouse up to 256 agents, a 256x256 random map beyond."""
    grid = warehouse_map() if SIZES.get(agents, "random-256") == "warehouse" else random_map(256, 256, 0.2, seed=0)
    return [random_instance(grid, agents, seed=1 + e, max_steps=max_steps) for e in range(episodes)]


def settings_for(server: FakeServer, scope: str, args: argparse.Namespace) -> LLMSettings:
    """The LLM detector against the scripted endpoint: no cache, so that every prompt is sent."""
    return LLMSettings(
        model=server.model, base_url=server.url, prompt=args.prompt, scope=scope, cache=False, preflight=False,
        timeout=120.0, max_in_flight=args.max_in_flight,
    )


def measure(server: FakeServer, batch: list[Instance], scope: str, args: argparse.Namespace) -> Row:
    """Every instance of ``batch`` with the LLM detector in ``scope``."""
    row = Row(batch[0].grid.name, batch[0].num_agents, scope)
    detector = CountingDetector(build_detector(settings_for(server, scope, args)))
    try:
        for inst in batch:
            t0 = time.perf_counter()
            run_episode(inst, RunConfig(method="llmdr", policy=args.policy, detector=detector.spec), detector=detector)
            row.seconds += time.perf_counter() - t0
            row.episodes += 1
    finally:
        detector.inner.close()
    row.totals = dict(detector.inner.summary())
    row.stalled = detector.stalled
    return row


def table_lines(rows: Sequence[Row]) -> list[str]:
    """A Markdown table of the rows."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    return lines + ["| " + " | ".join(r.cells()) + " |" for r in rows]


def _per_window(row: Row, key: str) -> float:
    return (row.stalled if key == "stalled" else row.totals.get(key, 0)) / max(1.0, row.totals.get("windows", 0))


def growth_lines(rows: Sequence[Row]) -> list[str]:
    """Per scope and from each size to the next: how much prompt tokens per window grew, next to
    how much the fleet and the stalled agents per window grew."""
    lines = []
    for scope in dict.fromkeys(r.scope for r in rows):
        mine = sorted((r for r in rows if r.scope == scope), key=lambda r: r.agents)
        steps = []
        for a, b in zip(mine, mine[1:]):
            if _per_window(a, "prompt_tokens") and _per_window(a, "stalled"):
                tokens = _per_window(b, "prompt_tokens") / _per_window(a, "prompt_tokens")
                stalled = _per_window(b, "stalled") / _per_window(a, "stalled")
                steps.append(f"x{tokens:.1f} from {a.agents} to {b.agents} agents (agents x{b.agents / a.agents:.1f}, "
                             f"stalled agents per window x{stalled:.1f})")
        if steps:
            lines.append(f"{scope}: prompt tokens per window " + "; ".join(steps))
    return lines


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="64,256,1024", help="team sizes, comma separated (default: 64,256,1024)")
    ap.add_argument("--episodes", type=int, default=1, help="instances per size (default: 1)")
    ap.add_argument("--max-steps", type=int, default=64, help="episode step limit (default: 64)")
    ap.add_argument("--policy", default="greedy", help="base policy (default: greedy)")
    ap.add_argument("--prompt", default="paper", help="paper | digest (default: paper)")
    ap.add_argument("--max-in-flight", type=int, default=4, help="concurrent requests (default: 4)")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    # the short step limit is below the instances' lower bound on purpose: only the windows matter
    warnings.filterwarnings("ignore", message=".*makespan lower bound.*")
    rows = []
    with FakeServer() as server:
        for agents in (int(a) for a in args.sizes.split(",")):
            t0 = time.perf_counter()
            batch = instances(agents, args.episodes, args.max_steps)
            print(f"{agents} agents: {len(batch)} instance(s) set up in {time.perf_counter() - t0:.1f} s", flush=True)
            for scope in ("fleet", *sorted(set(SCOPES) - {"fleet"})):
                rows.append(measure(server, batch, scope, args))
                print("  " + " ".join(rows[-1].cells()), flush=True)
    print()
    print(f"LLMDR with --detector llm:prompt={args.prompt}, policy {args.policy}, {args.episodes} episode(s) per size "
          f"of at most {args.max_steps} steps, max_in_flight {args.max_in_flight}; scripted endpoint (tokens = chars / 4)")
    print("\n".join(table_lines(rows)))
    print()
    print("\n".join(growth_lines(rows)))


if __name__ == "__main__":
    main()
