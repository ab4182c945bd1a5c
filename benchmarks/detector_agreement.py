"""Agreement of an LLM detector with the rule engine, on windows from greedy-policy runs.

Windows are collected from greedy + LLMDR (rule engine) episodes on the shared warehouse
sets; a seeded sample, half with a rule-engine deadlock where there are enough, is put to
the detector for each prompt and gate. Reported per configuration: per-agent deadlock
precision and recall (an agent is "deadlocked" when it is in some group), group match
(windows whose groups have exactly the rule engine's members), matched groups (their
number) and strategy match (the share of them with the same solution), exact match, and per window: model calls, tokens, seconds,
repairs and fallbacks (the fallback is ``none``, so a failed answer counts as "no deadlock").
Calls and tokens per episode follow from the windows per episode printed first.

Endpoints::

    python benchmarks/detector_agreement.py --scripted                  # the fake endpoint (rule-engine oracle)
    python benchmarks/detector_agreement.py --base-url http://localhost:8000/v1 --model qwen2.5-7b-instruct
    python benchmarks/detector_agreement.py --model gpt-4o-mini           # OpenAI, key in $OPENAI_API_KEY
    python benchmarks/detector_agreement.py --model gguf:/path/model.gguf --windows 6 --threads 2

The scripted endpoint reads each window back out of the prompt and answers as the rule
engine; it measures what the pipeline loses (prompt, transport, parser), not a model. The
``paper`` prompt shows no BFS distances, so the oracle falls back to Manhattan distance there.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llmdr import RunConfig, load_instance_set, run_episode
from llmdr.detection import DeadlockGroup, Detection, DetectionWindow, RuleDetector
from llmdr.instance import data_dir
from llmdr.llm import LLMSettings, build_detector


class _Recorder(RuleDetector):
    """The rule engine, keeping every window it is asked about and its answer."""

    def __init__(self) -> None:
        self.seen: list[tuple[DetectionWindow, Detection]] = []

    def detect(self, window: DetectionWindow) -> Detection:
        det = super().detect(window)
        self.seen.append((window, det))
        return det


def collect_windows(sets: list[str], instances: int, root: Path) -> tuple[list[tuple[DetectionWindow, Detection]], float]:
    """Every window of greedy + LLMDR (rules) episodes; returns them and the windows per episode."""
    rec = _Recorder()
    episodes = 0
    for name in sets:
        for inst in load_instance_set(f"paper100/{name}", data=root).instances[:instances]:
            run_episode(inst, RunConfig(method="llmdr", policy="greedy"), detector=rec)
            episodes += 1
    return rec.seen, len(rec.seen) / max(episodes, 1)


def sample_windows(seen: list[tuple[DetectionWindow, Detection]], n: int, seed: int) -> list[tuple[DetectionWindow, Detection]]:
    """``n`` windows, half with a rule-engine deadlock where there are enough."""
    rng = random.Random(seed)
    with_dl = [s for s in seen if s[1].groups]
    without = [s for s in seen if not s[1].groups]
    k = min(len(with_dl), n // 2)
    picked = rng.sample(with_dl, k) + rng.sample(without, min(len(without), n - k))
    return sorted(picked, key=lambda s: (s[0].start_step, s[0].agent_ids.tolist()))


def _members(groups: tuple[DeadlockGroup, ...]) -> set[int]:
    return {a for g in groups for a in g.agent_ids}


@dataclass
class Score:
    """Running agreement counts of one configuration."""

    windows: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    group_match: int = 0
    exact: int = 0
    matched_groups: int = 0
    same_solution: int = 0
    seconds: float = 0.0
    counts: dict[str, float] = field(default_factory=dict)

    def add(self, got: Detection, want: Detection, seconds: float) -> None:
        self.windows += 1
        g, w = _members(got.groups), _members(want.groups)
        self.tp, self.fp, self.fn = self.tp + len(g & w), self.fp + len(g - w), self.fn + len(w - g)
        got_sets = {g.agent_ids: g.strategy for g in got.groups}
        want_sets = {g.agent_ids: g.strategy for g in want.groups}
        self.group_match += set(got_sets) == set(want_sets)
        self.exact += got_sets == want_sets
        for ids, sol in want_sets.items():
            if ids in got_sets:
                self.matched_groups += 1
                self.same_solution += got_sets[ids] == sol
        self.seconds += seconds
        for k, v in got.info.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                self.counts[k] = self.counts.get(k, 0) + v

    def row(self) -> dict[str, float]:
        n = max(self.windows, 1)
        c = self.counts
        return {
            "precision": self.tp / (self.tp + self.fp) if self.tp + self.fp else 1.0,
            "recall": self.tp / (self.tp + self.fn) if self.tp + self.fn else 1.0,
            "group_match": self.group_match / n,
            "strategy_match": self.same_solution / self.matched_groups if self.matched_groups else float("nan"),
            "matched_groups": self.matched_groups,
            "exact": self.exact / n,
            "calls": c.get("llm_calls", 0) / n,
            "prompt_tokens": c.get("prompt_tokens", 0) / n,
            "completion_tokens": c.get("completion_tokens", 0) / n,
            "seconds": self.seconds / n,
            "repairs": c.get("repairs", 0) / n,
            "fallbacks": c.get("fallbacks", 0) / n,
            "cache_hits": c.get("cache_hits", 0) / n,
        }


def evaluate(sample: list[tuple[DetectionWindow, Detection]], settings: LLMSettings, progress: bool = True) -> dict[str, float]:
    """Put every window of ``sample`` to the detector of ``settings``; the per-window means of :class:`Score`."""
    detector = build_detector(settings)
    score = Score()
    try:
        for i, (window, want) in enumerate(sample):
            t0 = time.perf_counter()
            got = detector.detect(window)
            score.add(got, want, time.perf_counter() - t0)
            if progress:
                print(f"  {settings.prompt}/{settings.gate}: window {i + 1}/{len(sample)} {time.perf_counter() - t0:.1f} s",
                      file=sys.stderr, flush=True)
    finally:
        detector.close()
    return score.row()


COLUMNS = ("precision", "recall", "group_match", "matched_groups", "strategy_match", "exact", "calls", "prompt_tokens",
           "completion_tokens", "seconds", "repairs", "fallbacks")
TIMING_COLUMNS = ("seconds",)
"""Columns that vary from run to run; :func:`report_lines` leaves them out with ``timings=False``."""

Row = tuple[str, str, dict[str, float]]
"""One configuration: prompt, gate and its numbers."""


def table_lines(rows: list[Row], columns: tuple[str, ...] = COLUMNS) -> list[str]:
    """The agreement table: a header and one line per (prompt, gate) row.

    Args:
        rows: ``(prompt, gate, numbers)`` per configuration, as :func:`evaluate` returns them.
        columns: the numbers to show, in order.

    Returns:
        The lines, without newlines.
    """
    head = f"{'prompt':<7} {'gate':<5} " + " ".join(f"{c.replace('_', ' ')[:10]:>10}" for c in columns)
    return [head] + [f"{prompt:<7} {gate:<5} " + " ".join(_cell(c, row[c]) for c in columns) for prompt, gate, row in rows]


def _cell(column: str, value: float) -> str:
    if value != value:  # NaN: no group to compare
        return f"{'n/a':>10}"
    return f"{value:>10.0f}" if value >= 100 or column == "matched_groups" else f"{value:>10.3f}"


def episode_costs(sets: list[str], instances: int, root: Path, settings: LLMSettings) -> dict[str, float]:
    """Mean model calls, tokens and gated windows per greedy + LLMDR episode with this detector."""
    detector = build_detector(settings)
    totals: dict[str, float] = {}
    n = 0
    try:
        for name in sets:
            for inst in load_instance_set(f"paper100/{name}", data=root).instances[:instances]:
                ep = run_episode(inst, RunConfig(method="llmdr", policy="greedy", detector=detector.spec), detector=detector)
                for k, v in ep.result.extra.get("detector", {}).items():
                    totals[k] = totals.get(k, 0) + v
                totals["success"] = totals.get("success", 0) + ep.result.success
                n += 1
    finally:
        detector.close()
    return {k: v / max(n, 1) for k, v in totals.items()}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=None, help="benchmark data directory (default $LLMDR_DATA)")
    ap.add_argument("--sets", default="warehouse_32agents,warehouse_64agents", help="paper100 sets, comma-separated")
    ap.add_argument("--instances", type=int, default=2, help="first N instances of each set")
    ap.add_argument("--windows", type=int, default=40, help="windows in the sample")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scripted", action="store_true", help="use the fake endpoint (rule-engine oracle)")
    ap.add_argument("--model", default="scripted-oracle", help="model name, or gguf:PATH")
    ap.add_argument("--base-url", default=None)
    ap.add_argument("--api-key-env", default=None, help="variable holding the API key (default: $OPENAI_API_KEY for OpenAI only)")
    ap.add_argument("--prompts", default="paper,digest")
    ap.add_argument("--gates", default="none,rules")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--no-cache", action="store_true")
    ap.add_argument("--max-tokens", type=int, default=512)
    ap.add_argument("--threads", type=int, default=0, help="CPU threads of a gguf: model (0 = all)")
    ap.add_argument("--episodes", nargs="?", const="all", default=None, metavar="PROMPTS",
                    help="also run whole episodes per gate and report calls and tokens per episode "
                         "(for every prompt, or only the comma-separated PROMPTS)")
    ap.add_argument("--json", default=None, help="also write the rows here")
    return ap.parse_args(argv)


@dataclass
class Report:
    """Everything the benchmark prints: the window sample, the agreement rows and the episode costs."""

    model: str
    endpoint: str
    collected: int  # windows seen in the greedy + LLMDR (rules) episodes
    collected_with_deadlock: int
    windows_per_episode: float
    sampled: int
    sampled_with_deadlock: int
    agents_per_window: float  # candidate agents, mean over the sample
    rows: list[Row]
    per_episode: list[Row]


def endpoint_name(args: argparse.Namespace) -> str:
    """Where the detector's answers come from, in words."""
    if args.scripted:
        return "scripted endpoint"
    return args.base_url or ("local GGUF" if args.model.startswith("gguf:") else "OpenAI")


def wants_episodes(args: argparse.Namespace, prompt: str) -> bool:
    """Whether ``--episodes`` asks for whole episodes with ``prompt``."""
    return args.episodes is not None and (args.episodes == "all" or prompt in args.episodes.split(","))


def measure(args: argparse.Namespace, progress: bool = True) -> Report:
    """Collect and sample the windows, then score every (prompt, gate) of ``args`` on them.

    Args:
        args: the options of :func:`parse_args`.
        progress: print one line per window to stderr.

    Returns:
        The :class:`Report`; ``per_episode`` holds the prompts of ``args.episodes`` (none by default).
    """
    root = data_dir(args.data)
    sets = args.sets.split(",")
    seen, per_episode = collect_windows(sets, args.instances, root)
    sample = sample_windows(seen, args.windows, args.seed)
    report = Report(
        model=args.model, endpoint=endpoint_name(args), collected=len(seen),
        collected_with_deadlock=sum(bool(d.groups) for _, d in seen), windows_per_episode=per_episode,
        sampled=len(sample), sampled_with_deadlock=sum(bool(d.groups) for _, d in sample),
        agents_per_window=sum(w.num_candidates for w, _ in sample) / max(len(sample), 1), rows=[], per_episode=[],
    )
    server = None
    base_url = args.base_url
    if args.scripted:
        from llmdr.llm.fake_server import FakeServer

        server = FakeServer().start()
        base_url = server.url
    try:
        for prompt in args.prompts.split(","):
            for gate in args.gates.split(","):
                settings = settings_for(args, base_url, prompt, gate)
                report.rows.append((prompt, gate, evaluate(sample, settings, progress)))
                if wants_episodes(args, prompt):
                    report.per_episode.append((prompt, gate, episode_costs(sets, args.instances, root, settings)))
    finally:
        if server is not None:
            server.stop()
    return report


def settings_for(args: argparse.Namespace, base_url: str | None, prompt: str, gate: str) -> LLMSettings:
    """The detector of one configuration; a failed answer counts as "no deadlock" (fallback ``none``)."""
    return LLMSettings(
        model=args.model, base_url=base_url, api_key_env=args.api_key_env, prompt=prompt, gate=gate, fallback="none", scope="fleet",
        cache=not args.no_cache, cache_dir=args.cache_dir, max_tokens=args.max_tokens, threads=args.threads,
    )


def report_lines(report: Report, timings: bool = True) -> list[str]:
    """What the benchmark prints: the sample, the table and the per-episode costs.

    Args:
        report: the measured :class:`Report`.
        timings: include the columns that vary from run to run (seconds per window).

    Returns:
        The lines, without newlines.
    """
    r = report
    columns = COLUMNS if timings else tuple(c for c in COLUMNS if c not in TIMING_COLUMNS)
    lines = [
        f"windows: {r.collected} collected ({r.windows_per_episode:.1f} per episode, {r.collected_with_deadlock} with a "
        f"deadlock), {r.sampled} sampled ({r.sampled_with_deadlock} with a rule-engine deadlock), "
        f"{r.agents_per_window:.1f} candidate agents per window",
        f"detector: {r.model} at {r.endpoint}; per-window means; fallback none",
        *table_lines(r.rows, columns),
    ]
    for prompt, gate, c in r.per_episode:
        lines.append(
            f"per episode, {prompt}/{gate}: {c.get('llm_calls', 0) + c.get('gated', 0):.1f} windows, "
            f"{c.get('llm_calls', 0):.1f} calls, {c.get('prompt_tokens', 0):.0f} prompt + "
            f"{c.get('completion_tokens', 0):.0f} completion tokens, {c.get('gated', 0):.1f} skipped by the gate, "
            f"success {c.get('success', 0):.2f}"
        )
    return lines


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    report = measure(args)
    print("\n".join(report_lines(report)))
    if args.json:
        doc: dict[str, Any] = {
            "model": report.model, "endpoint": report.endpoint, "windows": report.sampled,
            "with_deadlock": report.sampled_with_deadlock, "windows_per_episode": report.windows_per_episode,
            "rows": [{"prompt": p, "gate": g, **r} for p, g, r in report.rows],
            "per_episode": [{"prompt": p, "gate": g, **c} for p, g, c in report.per_episode],
        }
        Path(args.json).write_text(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
