"""Every number in README.md, produced here: regenerate the README's blocks, or check them.

The README marks each block this script writes with HTML comments (invisible on GitHub)::

    <!-- generated: NAME (python benchmarks/readme.py) --> ... <!-- end generated -->
    <!-- measured: NAME (python benchmarks/readme.py ...) --> ... <!-- end measured -->

``generated`` blocks are deterministic (episode tables, the scripted detector benchmark,
the figure's caption, the shipped model's size, the prompt hash): ``--check`` remakes them
in memory and fails with a unified diff naming the block when one differs, and re-renders
the figure and compares its decoded pixels with ``docs/``. ``measured`` blocks hold numbers
that cannot be re-measured in CI (timings, a local GGUF model): each says when and with
which command it was measured, ``--write`` re-measures the timings, ``--measure local-model
--model gguf:PATH`` the local model, and ``--check`` only checks that they are labelled.

Usage::

    python benchmarks/readme.py --check                  # what tests/test_readme.py runs
    python benchmarks/readme.py --write                  # every generated block, the figure, the timings
    python benchmarks/readme.py --write --only default-run figure
    python benchmarks/readme.py --measure local-model --model gguf:/path/qwen2.5-coder-1.5b-instruct-q4_k_m.gguf

Needs the test extra (Pillow, onnx, openai) and the shared data (``$LLMDR_DATA`` or
``../shared/benchmarks`` next to the checkout) for the detector benchmark.
"""

from __future__ import annotations

import argparse
import datetime
import difflib
import functools
import inspect
import os
import re
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import detector_agreement as agreement
import render_readme_figure as figure

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
WRAP = 96
"""Line width of the README's generated paragraphs."""
TIMING_COLUMNS = ("s",)
"""Columns of ``llmdr run``'s table that vary from run to run: left out of the README's copy."""
AGREEMENT_ARGS = ["--scripted", "--episodes", "paper"]
"""The README's detector benchmark: ``python benchmarks/detector_agreement.py --scripted --episodes paper``
(whole episodes for one prompt only: they take most of its 15 s)."""

BLOCK = re.compile(r"<!-- (generated|measured): ([a-z0-9-]+)[^>]*?-->(.*?)<!-- end \1 -->", re.S)
OPENER = re.compile(r"<!-- (generated|measured): ")


class ReadmeError(Exception):
    """The README's markers are broken, or a block cannot be made."""


@dataclass(frozen=True)
class Block:
    """One marked block of the README: its kind, name and the span of its body."""

    kind: str  # generated | measured
    name: str
    body: str
    start: int
    end: int


def find_blocks(text: str) -> dict[str, Block]:
    """Every marked block of ``text`` by name.

    Raises:
        ReadmeError: on an opener without its end marker, or a name used twice.
    """
    blocks: dict[str, Block] = {}
    for m in BLOCK.finditer(text):
        if m.group(2) in blocks:
            raise ReadmeError(f"block {m.group(2)!r} appears twice")
        if OPENER.search(m.group(3)):
            raise ReadmeError(f"block {m.group(2)!r} holds another opener: an end marker is missing")
        blocks[m.group(2)] = Block(m.group(1), m.group(2), m.group(3), m.start(3), m.end(3))
    if len(blocks) != len(OPENER.findall(text)):
        raise ReadmeError("an opening marker has no end marker")
    return blocks


def replace_bodies(text: str, bodies: dict[str, str]) -> str:
    """``text`` with the body of each named block replaced."""
    blocks = sorted(find_blocks(text).values(), key=lambda b: b.start, reverse=True)
    for b in blocks:
        if b.name in bodies:
            text = text[: b.start] + bodies[b.name] + text[b.end :]
    return text


# -- llmdr run's table, without its timing column ----------------------------------------

BOX_LINE = re.compile(r"^[┏┃┡│└├┠┢╇━]")


def drop_columns(output: str, names: tuple[str, ...] = TIMING_COLUMNS) -> str:
    """A rich box table printed by ``llmdr run`` with the columns ``names`` cut out.

    Args:
        output: the command's stdout (title, table, caption).
        names: headers of the columns to drop; absent ones are ignored.

    Returns:
        The output, lines right-stripped, the title and caption re-centred on the narrower table.
    """
    lines = [line.rstrip() for line in output.strip("\n").splitlines()]
    rows = [i for i, line in enumerate(lines) if BOX_LINE.match(line)]
    if not rows:
        raise ReadmeError(f"no table in the output of llmdr run:\n{output}")
    header = next(line for line in lines if line.startswith("┃"))
    seps = [i for i, ch in enumerate(header) if ch == "┃"]
    cells = [header[a + 1 : b].strip() for a, b in zip(seps, seps[1:])]
    for name in names:
        if name in cells[1:]:
            j = cells.index(name)
            a, b = seps[j], seps[j + 1]
            for i in rows:
                lines[i] = lines[i][:a] + lines[i][b:]
            seps = [s if s < a else s - (b - a) for s in seps if s != a]
            cells.pop(j)
    width = len(lines[rows[0]])
    title, caption = lines[: rows[0]], lines[rows[-1] + 1 :]
    return "\n".join(_centred(title, width) + lines[rows[0] : rows[-1] + 1] + _centred(caption, width))


def _centred(lines: list[str], width: int) -> list[str]:
    """The words of ``lines`` wrapped to ``width`` and centred, as rich lays out a title or caption."""
    words = " ".join(line.strip() for line in lines).strip()
    return [line.center(width).rstrip() for line in textwrap.wrap(words, width)] if words else []


def table_cells(output: str) -> dict[str, dict[str, str]]:
    """``{method label: {column: cell}}`` of the table that ``llmdr run`` printed."""
    header = next(line for line in output.splitlines() if line.startswith("┃"))
    names = [c.strip() for c in header.strip("┃").split("┃")]
    out = {}
    for line in output.splitlines():
        if line.startswith("│"):
            cells = [c.strip() for c in line.strip("│").split("│")]
            out[cells[0]] = dict(zip(names, cells))
    return out


def outcome(cells: dict[str, str]) -> str:
    """One clause about one row: whether every agent arrived, and in how many steps."""
    if cells.get("success") != "yes":
        return f"does not finish within {cells['EL']} steps"
    if cells.get("EL") == cells.get("LB"):
        return f"finishes in {cells['EL']} steps, the makespan lower bound (LB)"
    return f"finishes in {cells['EL']} steps (LB {cells['LB']})"


def summary(output: str, command: str) -> str:
    """A sentence on each row of ``llmdr run``'s table: ``learned`` alone ..., with LLMDR ...."""
    rows = table_cells(output)
    missing = {"success", "EL", "LB"} - {c for cells in rows.values() for c in cells}
    if missing or not rows:
        raise ReadmeError(f"llmdr run's table has no rows or lacks the columns {sorted(missing)}:\n{output}")
    parts = [f"`{label}` {outcome(cells)}" for label, cells in rows.items()]
    return f"`{command}`: " + "; ".join(parts) + "."


# -- the blocks --------------------------------------------------------------------------


@dataclass
class Sources:
    """What the blocks are made from, each computed once and only when a block needs it."""

    data: str | None = None
    measured: dict[str, str] = field(default_factory=dict)

    @cached_property
    def run_default(self) -> str:
        return figure.run_cli(["run"])

    @cached_property
    def run_greedy(self) -> str:
        return figure.run_cli(["run", "--policy", "greedy"])

    @cached_property
    def figure(self) -> figure.Figure:
        return figure.make_figure(*figure.default_run_documents())

    @cached_property
    def agreement(self) -> agreement.Report:
        args = AGREEMENT_ARGS + ["--no-cache"] + (["--data", self.data] if self.data else [])
        return agreement.measure(agreement.parse_args(args), progress=False)


def block_default_run(src: Sources) -> str:
    """``llmdr run``'s output (no timing column) and what it shows, for the default and greedy."""
    prose = (f"The wall-time column `s` is left out here (it varies from run to run). "
             f"{summary(src.run_default, 'llmdr run')} With the built-in shortest-path policy, "
             f"{summary(src.run_greedy, 'llmdr run --policy greedy')}")
    return "\n```text\n$ llmdr run\n" + drop_columns(src.run_default) + "\n```\n\n" + fill(prose) + "\n"


def fill(text: str) -> str:
    """A README paragraph wrapped as the hand-written ones are (no line breaks inside code spans)."""
    return textwrap.fill(text, WRAP, break_long_words=False, break_on_hyphens=False)


def block_figure(src: Sources) -> str:
    """The figure's image line and caption."""
    image, _, text = figure.caption(src.figure).partition("\n\n")
    return f"\n{image}\n\n{fill(text)}\n"


def _row(rows: list[agreement.Row], prompt: str, gate: str) -> dict[str, float]:
    for p, g, r in rows:
        if (p, g) == (prompt, gate):
            return r
    raise ReadmeError(f"the detector benchmark has no {prompt}/{gate} row")


def block_agreement(src: Sources) -> str:
    """The scripted detector benchmark's output (no timing column) and what the gate saves."""
    r = src.agreement
    full, gated = _row(r.per_episode, "paper", "none"), _row(r.per_episode, "paper", "rules")
    calls = 1 - gated["llm_calls"] / full["llm_calls"]
    tokens = 1 - gated["prompt_tokens"] / full["prompt_tokens"]
    keys = ("precision", "recall", "group_match", "strategy_match", "exact")
    same = all(_row(r.rows, p, "none")[k] == _row(r.rows, p, "rules")[k] for p in ("paper", "digest") for k in keys)
    decisions = "with the same decisions" if same else "but the decisions differ (see the table)"
    intro = (
        f"Scripted endpoint (`python benchmarks/detector_agreement.py {' '.join(AGREEMENT_ARGS)}`: the fake server "
        "reads each window back out of the prompt and answers as the rule engine; this measures what the prompt, "
        "transport and parser lose, not a model). Per-window means; the fake server counts a token as four "
        "characters; the `seconds` column is left out (it varies from run to run):"
    )
    table = "\n".join(agreement.report_lines(r, timings=False))
    after = f"So the gate cuts calls per episode by {calls:.0%} and prompt tokens by {tokens:.0%} here, {decisions}."
    return f"\n{fill(intro)}\n\n```text\n{table}\n```\n\n{fill(after)}\n"


def block_gate_share(src: Sources) -> str:
    """Inline: how many windows the gate passes, and how big a gated prompt is."""
    r = src.agreement
    full, gated = _row(r.rows, "paper", "none"), _row(r.rows, "paper", "rules")
    size = (gated["prompt_tokens"] / gated["calls"]) / (full["prompt_tokens"] / full["calls"])
    return (f"{r.collected_with_deadlock} of {r.collected} windows had such an agent, and a gated prompt is about "
            f"{size:.0%} of the size of a full one")


def block_model_size(src: Sources) -> str:
    """Inline: the shipped ONNX model's parameters and file size."""
    import onnx
    import onnx.numpy_helper

    from llmdr.learned.onnx_policy import shipped_model_path

    path = shipped_model_path()
    params = sum(onnx.numpy_helper.to_array(t).size for t in onnx.load(str(path)).graph.initializer)
    return f"about {params / 1000:.0f}k parameters, {path.stat().st_size / 1000:.0f} kB of ONNX inside the package"


def block_prompt_spec(src: Sources) -> str:
    """Inline: the start of the spec an LLM detector writes into every result (with the prompt hash)."""
    from llmdr.llm import LLMSettings

    spec = LLMSettings(model="gpt-4o").spec
    text = spec() if callable(spec) else str(spec)
    return "`" + ",".join(text.split(",")[:3]) + ",...`"


GENERATED: dict[str, Callable[[Sources], str]] = {
    "default-run": block_default_run,
    "figure": block_figure,
    "agreement": block_agreement,
    "gate-share": block_gate_share,
    "model-size": block_model_size,
    "prompt-spec": block_prompt_spec,
}
"""Every checked block, by name."""


# -- measured blocks ---------------------------------------------------------------------

MEASURED_LABEL = "measured on "


def today() -> str:
    return datetime.date.today().isoformat()


def measure_render_timings(src: Sources) -> str:
    """Inline: seconds to render a 64-agent warehouse episode as SVG, GIF and HTML (one run each)."""
    import json

    from llmdr.render import RenderOptions, render_document

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.json"
        figure.run_cli(["run", "--agents", "64", "--method", "base", "--out", str(path)])
        doc = json.loads(path.read_text())
        seconds = {}
        for kind in ("svg", "gif", "html"):
            t0 = time.perf_counter()
            render_document(doc, Path(tmp) / f"run.{kind}", RenderOptions())
            seconds[kind] = time.perf_counter() - t0
    h, w = len(doc["grid"]), len(doc["grid"][0])
    return (f"A {w}x{h} warehouse with {len(doc['paths'])} agents and {doc['steps']} steps renders in "
            f"{seconds['svg']:.2f} s (SVG), {seconds['gif']:.2f} s (GIF) and {seconds['html']:.2f} s (HTML) "
            f"({MEASURED_LABEL}{today()} with `python benchmarks/readme.py --write`, one run each on this "
            "project's 2-core machine; timings, so not checked by CI)")


def measure_local_model(args: argparse.Namespace) -> str:
    """The detector benchmark with a local GGUF model (``--model gguf:PATH``), labelled."""
    if not args.model or not args.model.startswith("gguf:"):
        raise ReadmeError("--measure local-model needs --model gguf:PATH")
    name = Path(args.model[len("gguf:"):]).name
    options = ["--windows", str(args.windows), "--threads", str(args.threads)]
    data = ["--data", args.data] if args.data else []
    report = agreement.measure(agreement.parse_args(["--model", args.model, *options, *data]))
    report.model = name
    label = (f"{MEASURED_LABEL.capitalize()}{today()} with `python benchmarks/readme.py --measure local-model "
             f"--model gguf:{name} {' '.join(options)}` (in-process, {os.cpu_count()} CPU cores); not checked by CI: "
             "it needs the model file and minutes of CPU per window.")
    return f"\n{fill(label)}\n\n```text\n" + "\n".join(agreement.report_lines(report)) + "\n```\n"


def measure_bench(name: str, limit: int | None, what: str, args: argparse.Namespace) -> str:
    """A shipped bench config as a report table: ``llmdr bench NAME`` into ``--results`` (default
    ``results/NAME.jsonl``, resuming what is there), then ``llmdr report`` on it; both through the
    CLI, as a user runs them. ``what`` says in the label which policy and instances ran."""
    from llmdr.bench.config import load_bench_config

    results = Path(args.results or ROOT / "results" / f"{name}.jsonl")
    data = ["--data", args.data] if args.data else []
    cut = ["--limit", str(limit)] if limit else []
    bench = ["bench", name, "--workers", str(args.workers), "--out", str(results), "--no-progress", *cut, *data]
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "llmdr", *bench], capture_output=True, text=True)
    if done.returncode != 0:
        raise ReadmeError(f"llmdr {' '.join(bench)} failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    with tempfile.TemporaryDirectory() as tmp:
        report = subprocess.run([sys.executable, "-m", "llmdr", "report", str(results), "--out-dir", tmp, "--no-plots"],
                                capture_output=True, text=True)
        if report.returncode != 0:
            raise ReadmeError(f"llmdr report failed ({report.returncode}): {report.stderr.strip()[-400:]}")
        table = (Path(tmp) / "results.md").read_text().strip()
    cfg = load_bench_config(name)
    label = (f"{MEASURED_LABEL.capitalize()}{today()} with `python benchmarks/readme.py --measure {name}` "
             f"(`llmdr bench {name} --workers {args.workers}{' --limit ' + str(limit) if limit else ''}`, then "
             f"`llmdr report`; {what}); not checked by CI: {len(cfg.methods)} columns, minutes of runs "
             f"(this run: {time.monotonic() - t0:.0f} s of wall time, resumed rows not counted).")
    return f"\n{fill(label)}\n\n{table}\n"


def measure_extensions(args: argparse.Namespace) -> str:
    """The ``extensions`` bench (the paper's loop, plus one extension at a time) as a report table."""
    return measure_bench("extensions", None, "the shipped learned policy, the rule engine, all 100 instances of "
                         "`paper100/warehouse_64agents`, seed 0", args)


def measure_table1(args: argparse.Namespace) -> str:
    """The ``table1`` bench (the paper's base models alone and with LLMDR) on the first 20 instances per size."""
    return measure_bench("table1", 20, "llmdr's own weights for each architecture, the rule engine, the first 20 "
                         "instances of each `paper300/warehouse_*` set, seed 0", args)


def measure_solvers(args: argparse.Namespace) -> str:
    """``benchmarks/solvers.py``'s table (base, base+LLMDR, PIBT, LaCAM on paper100 and corridor maps).

    Runs it with ``--limit 8 --workers W --out results/solvers.json`` (a file left by an earlier run is replaced:
    its rows may come from other code), or, with ``--results FILE``, prints the table of a file it wrote before.
    The label's date is the results file's: the day its episodes ran.
    """
    script = str(ROOT / "benchmarks" / "solvers.py")
    if args.results:
        results = Path(args.results)
        if not results.is_file():
            raise ReadmeError(f"--results {results}: no such file")
        source = f"; printed from `{results.name}`, written by an earlier run"
    else:
        results = ROOT / "results" / "solvers.json"
        data = ["--data", args.data] if args.data else []
        run = [sys.executable, script, "--limit", "8", "--workers", str(args.workers), "--out", str(results), *data]
        done = subprocess.run(run, capture_output=True, text=True)
        if done.returncode != 0:
            raise ReadmeError(f"solvers.py failed ({done.returncode}): {done.stderr.strip()[-400:]}")
        source = ""
    shown = subprocess.run([sys.executable, script, "--table-from", str(results)], capture_output=True, text=True)
    if shown.returncode != 0:
        raise ReadmeError(f"solvers.py --table-from failed: {shown.stderr.strip()[-400:]}")
    ran = datetime.date.fromtimestamp(results.stat().st_mtime).isoformat()
    label = (f"{MEASURED_LABEL.capitalize()}{ran} with `python benchmarks/readme.py --measure solvers` "
             f"(`benchmarks/solvers.py --limit 8 --workers {args.workers}`: the first 8 instances of each set, "
             f"seed 0, every trajectory validated{source}); not checked by CI: about 450 episodes take minutes.")
    return f"\n{fill(label)}\n\n{shown.stdout.strip()}\n"


SCRIPT_BLOCKS: dict[str, tuple[str, ...]] = {
    "lacam-speed": ("lacam_speed.py", "--limit", "100", "--time", "1", "--refine", "1"),
    "heldout": ("heldout.py", "--policies", "learned", "learned:weights=ordered"),
    "expert-ties": ("expert_ties.py",),
    "solvers-paper100": ("solvers.py", "--limit", "100", "--workers", "2", "--methods", "base+llmdr", "lacam", "--sets",
                         "paper100"),
    "setup-speed": ("setup_speed.py",),
    "resolver-speed": ("resolver_speed.py", "--instances", "10"),
    "resolver-speed-limits": ("resolver_speed.py", "--instances", "4", "--sizes", "warehouse:64,warehouse:256,random256:1024",
                              "--limits", "0.5,1,2,4"),
    "resolver-speed-dcc": ("resolver_speed.py", "--instances", "3", "--sizes", "warehouse:64", "--policy", "dcc",
                           "--target", "1.25"),
    "scale": ("scale.py", "--instances", "10", "--workers", "2"),
    "suite-speed": ("suite_speed.py", "--workers", "2", "--profile-limit", "0"),
    "llm-scale": ("llm_scale.py", "--episodes", "2"),
    "dcc-ratio": ("dcc_ratio.py",),
    "joint-speed": ("joint_speed.py",),
    "knot-speed": ("knot_speed.py",),
    "obs-speed": ("obs_speed.py",),
    "pogema-schedule": ("pogema_schedule.py", "--instances", "10"),
    "pogema": ("pogema_bench.py", "--set", "warehouse", "--agents", "32,64,192", "--limit", "8"),
    "pogema-random": ("pogema_bench.py", "--set", "random", "--agents", "16,32,64", "--limit", "8"),
    "pogema-mazes": ("pogema_bench.py", "--set", "mazes", "--agents", "16,32,64", "--limit", "8"),
}
"""Measured blocks that hold one benchmark script's printed output, with the script's arguments."""


def measure_script(name: str, args: argparse.Namespace) -> str:
    """Run ``benchmarks/SCRIPT`` of :data:`SCRIPT_BLOCKS` ``[name]`` and return its output, labelled."""
    script, *options = SCRIPT_BLOCKS[name]
    data = ["--data", args.data] if args.data and script in ("lacam_speed.py", "suite_speed.py") else []
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *options, *data],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise ReadmeError(f"{script} failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    command = " ".join(["python", f"benchmarks/{script}", *options])
    label = (f"{MEASURED_LABEL.capitalize()}{today()} with `python benchmarks/readme.py --measure {name}` "
             f"(`{command}`) on this project's 2-core machine; not checked by CI (timings, or minutes of runs).")
    return f"\n{fill(label)}\n\n```\n{done.stdout.strip()}\n```\n"


MEASURED: dict[str, Callable[[Sources], str]] = {"render-timings": measure_render_timings}
"""Measured blocks that ``--write`` re-measures; ``local-model`` and ``extensions`` are re-measured by ``--measure`` only."""
MEASURED_NAMES = ("render-timings", "local-model", "extensions", "table1", "solvers", *SCRIPT_BLOCKS)
MEASURE_COMMANDS: dict[str, Callable[[argparse.Namespace], str]] = {
    "local-model": measure_local_model, "extensions": measure_extensions, "table1": measure_table1,
    "solvers": measure_solvers,
    **{name: functools.partial(measure_script, name) for name in SCRIPT_BLOCKS},
}


# -- facts stated in the prose (no markers: the value is checked where the README says it) --


@dataclass(frozen=True)
class Fact:
    """A default the README's prose states: ``phrase`` with ``{}`` where the code's value goes."""

    phrase: str
    value: Callable[[], object]


def _default(cls: Any, name: str) -> object:
    value = inspect.signature(cls).parameters[name].default
    return int(value) if isinstance(value, float) and value.is_integer() else value


def _facts() -> list[Fact]:
    from llmdr import RunConfig, detection, warehouse_map
    from llmdr.cli import run as cli_run
    from llmdr.strategies import StrategizedPibt

    return [
        Fact("(`warehouse-10-20-10-2-1`, {})", lambda: "x".join(map(str, warehouse_map("warehouse-10-20-10-2-1").obstacles.shape))),
        Fact("random starts and goals for {} agents", lambda: cli_run.DEFAULT_AGENTS),
        Fact("(EPL, default {}) steps", lambda: RunConfig().plan_length),
        Fact("(DWL, default {}) actions of the plan", lambda: RunConfig().detection_window),
        Fact("every agent in the {0}x{0} square around one of them", lambda: 2 * detection.VIEW_RADIUS + 1),
        Fact("deadlocked agents within Manhattan distance {}", lambda: detection.GROUP_DISTANCE),
        Fact("goal is more than {} (Manhattan) away", lambda: detection.FAR_GOAL),
        Fact("a resolution runs `resolve_steps` = {} strategized-PIBT steps", lambda: RunConfig().resolve_steps),
        Fact("(each such cell costs `block_cost` = {} extra steps)", lambda: _default(StrategizedPibt, "block_cost")),
        Fact("a member that was in a group less than {} steps before", lambda: _default(StrategizedPibt, "memory")),
    ]


def check_facts(text: str) -> list[str]:
    """Problems with the defaults the prose states: each phrase must appear with the code's value."""
    flat = " ".join(text.split())
    problems = []
    for fact in _facts():
        try:
            want = fact.phrase.format(fact.value())
        except (AttributeError, KeyError, ImportError, TypeError) as exc:
            problems.append(f"cannot read the code's value for {fact.phrase!r} ({exc!r}): update this fact in "
                            "benchmarks/readme.py")
            continue
        if want not in flat:
            problems.append(f"the README no longer says {want!r} (the code's value): update the sentence, or this "
                            "fact in benchmarks/readme.py")
    return problems


# -- check and write ---------------------------------------------------------------------


def check_blocks(text: str, src: Sources, only: list[str] | None = None) -> list[str]:
    """Problems with the README's blocks: a unified diff per generated block that differs."""
    blocks = find_blocks(text)
    problems = [f"unknown block {n!r} in the README" for n in blocks if n not in GENERATED and n not in MEASURED_NAMES]
    for name in [*GENERATED, *MEASURED_NAMES]:
        if only and name not in only:
            continue
        if name not in blocks:
            problems.append(f"block {name!r} is missing from the README")
        elif name in MEASURED_NAMES:
            if MEASURED_LABEL not in blocks[name].body.lower():
                problems.append(f"measured block {name!r} does not say when it was measured ({MEASURED_LABEL!r})")
        else:
            want = GENERATED[name](src)
            if want != blocks[name].body:
                diff = difflib.unified_diff(blocks[name].body.splitlines(), want.splitlines(), f"README.md [{name}]",
                                            f"regenerated [{name}]", lineterm="")
                problems.append(f"block {name!r} is out of date (python benchmarks/readme.py --write):\n" + "\n".join(diff))
    return problems


def same_pixels(a: Path, b: Path) -> bool:
    """Whether two images (every frame of a GIF) decode to the same RGBA pixels."""
    from PIL import Image, ImageSequence

    with Image.open(a) as ia, Image.open(b) as ib:
        fa = [f.convert("RGBA").tobytes() for f in ImageSequence.Iterator(ia)]
        fb = [f.convert("RGBA").tobytes() for f in ImageSequence.Iterator(ib)]
        return ia.size == ib.size and fa == fb


def check_figure(src: Sources, docs: Path = DOCS) -> list[str]:
    """Problems with ``docs/``'s figure: files whose re-rendered pixels differ."""
    with tempfile.TemporaryDirectory() as tmp:
        made = figure.write_figure(src.figure, Path(tmp))
        return [f"{docs / p.name} differs from a fresh render (python benchmarks/readme.py --write)"
                for p in made if not (docs / p.name).is_file() or not same_pixels(docs / p.name, p)]


def write(path: Path, src: Sources, only: list[str] | None, timings: bool) -> str:
    """Regenerate the blocks (and the figure) of ``only`` (default: all) in ``path``.

    Every block is made before anything is written, so a failure leaves the README as it was.

    Returns:
        A line naming the blocks that changed and those that did not.
    """
    text = path.read_text()
    blocks = find_blocks(text)
    missing = [n for n in GENERATED if n not in blocks and (not only or n in only)]
    if missing:
        raise ReadmeError(f"blocks missing from {path}: {', '.join(missing)} (put their markers back)")
    bodies = {n: GENERATED[n](src) for n in GENERATED if not only or n in only}
    if timings:
        bodies |= {n: f(src) for n, f in MEASURED.items() if (not only or n in only) and n in blocks}
    if "figure" in bodies:
        figure.write_figure(src.figure, DOCS)
    path.write_text(replace_bodies(text, bodies))
    changed = [n for n in bodies if bodies[n] != blocks[n].body]
    same = [n for n in bodies if n not in changed]
    return f"{path}: changed {', '.join(changed) or 'nothing'}; unchanged {', '.join(same) or 'nothing'}"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="exit 1 with a diff when a generated block is out of date")
    mode.add_argument("--write", action="store_true", help="regenerate the blocks, the figure and the timings")
    mode.add_argument("--measure", choices=sorted(MEASURE_COMMANDS), help="re-measure one measured block")
    ap.add_argument("--only", nargs="+", metavar="BLOCK", help=f"only these blocks: {', '.join([*GENERATED, *MEASURED_NAMES, 'facts'])}")
    ap.add_argument("--no-timings", action="store_true", help="with --write: keep the measured timings as they are")
    ap.add_argument("--readme", type=Path, default=README)
    ap.add_argument("--data", default=None, help="benchmark data directory (default $LLMDR_DATA)")
    ap.add_argument("--model", default=None, help="--measure local-model: gguf:PATH")
    ap.add_argument("--windows", type=int, default=8, help="--measure local-model: windows in the sample")
    ap.add_argument("--threads", type=int, default=0, help="--measure local-model: CPU threads (0 = all)")
    ap.add_argument("--results", default=None, help="--measure extensions / solvers: results file (default results/extensions.jsonl, results/solvers.json)")
    ap.add_argument("--workers", type=int, default=2, help="--measure extensions: bench workers")
    return ap.parse_args(argv)


def default_data(chosen: str | None) -> str | None:
    """``chosen``, else ``$LLMDR_DATA``, else ``../shared/benchmarks`` next to the checkout where it exists."""
    beside = ROOT.parent / "shared" / "benchmarks"
    if chosen is None and not os.environ.get("LLMDR_DATA") and beside.is_dir():
        return str(beside)
    return chosen


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.data = default_data(args.data)
    src = Sources(data=args.data)
    try:
        if args.measure:
            body = MEASURE_COMMANDS[args.measure](args)  # minutes, maybe: read the README after it
            args.readme.write_text(replace_bodies(args.readme.read_text(), {args.measure: body}))
            print(f"{args.readme}: {args.measure} re-measured")
            return 0
        if args.write:
            print(write(args.readme, src, args.only, not args.no_timings))
            return 0
        problems = check_blocks(args.readme.read_text(), src, args.only)
        if not args.only or "facts" in args.only:
            problems += check_facts(args.readme.read_text())
        if not args.only or "figure" in args.only:
            problems += check_figure(src)
    except (ReadmeError, RuntimeError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n\n".join(problems) if problems else f"{args.readme}: every generated block is up to date")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

