"""``llmdr bench``: the paper's experiments as a user runs them.

Only the public API of :mod:`llmdr.bench` is called here.

Exit status: 0 when every episode of the plan is in the results file without an error; 1
when some episode raised (in this run, or in an earlier one and not retried), after a summary
of the errors; 2 for a usage or config error, a results path that cannot be written, or a
results file another run is writing; 130 when interrupted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from llmdr import ui
from llmdr.bench import (
    BenchConfig,
    BenchConfigError,
    BenchRun,
    Plan,
    config_from_flags,
    load_bench_config,
    read_results,
    run_bench,
    shipped_configs,
    summarize,
    to_markdown,
)
from llmdr.errors import LlmdrError
from llmdr.ui import make_console

console = make_console(stderr=True)
EXIT_ERRORS = 1  # some episode raised


class ProgressBar:
    """A rich progress bar fed by :func:`llmdr.bench.run_bench`'s callbacks: done/total, ETA, running SR."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.progress: Progress | None = None
        self.task: TaskID | None = None
        self.rows = self.successes = self.errors = 0

    def start(self, plan: Plan, skipped: int) -> None:
        """Show the detector notes, then the bar (``skipped`` rows were already in the file)."""
        for label, choice in plan.choices.items():
            if choice.note:
                ui.note(console, f"{label}: {choice.note}")
        if skipped:
            console.print(f"resuming: {skipped} of {plan.rows} rows already in the results file")
        if not self.enabled:
            return
        self.progress = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("ETA"),
            TimeRemainingColumn(), TimeElapsedColumn(), TextColumn("{task.fields[status]}"), console=console,
        )
        self.progress.start()
        self.task = self.progress.add_task(plan.config.name, total=plan.rows, completed=skipped, status="")

    def row(self, row: dict[str, Any]) -> None:
        """Count one finished row and refresh the running SR."""
        self.rows += 1
        self.successes += bool(row.get("success")) and not row.get("error")
        self.errors += bool(row.get("error"))
        if self.progress is not None and self.task is not None:
            ok = self.rows - self.errors
            sr = f"SR {100.0 * self.successes / ok:.1f}%" if ok else "SR -"
            status = sr + (f"  errors {self.errors}" if self.errors else "")
            self.progress.update(self.task, advance=1, status=status)

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def _bench_config(
    targets: list[str], instances: list[str] | None, methods: str | None, policy: str | None,
    limit: int | None, seeds: list[int] | None,
) -> BenchConfig:
    """The config named by the arguments: a YAML file / shipped name, or the flag form."""
    if instances or methods:
        sets = [*(instances or []), *targets]
        if not sets:
            raise typer.BadParameter("--methods needs instance sets: --instances SET.json [SET.json ...]")
        return config_from_flags(sets, methods or "base,base+llmdr(rules)", policy, limit, seeds)
    if len(targets) != 1:
        raise typer.BadParameter(f"give one CONFIG (a YAML file or one of {shipped_configs()}), or --instances")
    return load_bench_config(targets[0]).with_overrides(
        policy=policy, limit=limit, seeds=tuple(seeds) if seeds else None,
    )


def bench(
    targets: Annotated[list[str] | None, typer.Argument(
        help="CONFIG.yaml or a shipped config (table1, table2, table3, extensions, scale, pogema, pogema-finish; --list); with --instances: more sets", show_default=False,
    )] = None,
    instances: Annotated[list[str] | None, typer.Option(
        "--instances", help="instance set (JSON path or e.g. paper100/warehouse_64agents; globs allowed)",
    )] = None,
    methods: Annotated[str | None, typer.Option(
        help="comma-separated methods, e.g. base,base+shield,base+llmdr(rules),pibt [default: base,base+llmdr(rules)]",
    )] = None,
    policy: Annotated[str | None, typer.Option(help="the policy 'base' stands for (default: the config's)")] = None,
    limit: Annotated[int | None, typer.Option(help="run the first N instances of each set")] = None,
    seed: Annotated[list[int] | None, typer.Option(help="seed(s); repeat for several")] = None,
    out: Annotated[Path | None, typer.Option(help="results JSONL (default: results/CONFIG.jsonl); resumed if present")] = None,
    workers: Annotated[int | None, typer.Option(
        min=1, help="worker processes, >= 1 (default: the cores; 1 = this process)",
    )] = None,
    ray: Annotated[str | None, typer.Option(help="run on Ray: 'local', 'auto' or HOST:PORT (pip install 'llmdr[ray]')")] = None,
    data: Annotated[Path | None, typer.Option(help="data directory (default $LLMDR_DATA)")] = None,
    trajectories: Annotated[Path | None, typer.Option(help="save every trajectory under this folder")] = None,
    retry_errors: Annotated[bool, typer.Option(help="run again the episodes recorded with an error")] = False,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
    report: Annotated[bool, typer.Option(help="print the Markdown table at the end")] = True,
    list_configs: Annotated[bool, typer.Option("--list", help="list the shipped configs and exit")] = False,
) -> None:
    """Run a benchmark: every (set, instance, method, parameters, seed) episode, in parallel, resumable."""
    if list_configs:
        typer.echo("\n".join(shipped_configs()))
        return
    bar = ProgressBar(progress)
    try:
        config = _bench_config(list(targets or []), instances, methods, policy, limit, seed)
        path = out or Path("results") / f"{config.name}.jsonl"
        run = run_bench(config, path, workers=workers, ray_address=ray, data=data, trajectory_dir=trajectories,
                        retry_errors=retry_errors, on_start=bar.start, on_row=bar.row, on_warning=_warn)
    except (BenchConfigError, LlmdrError, ValueError, FileNotFoundError, ImportError) as exc:
        bar.stop()
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        bar.stop()
        console.print("interrupted: finished episodes are in the results file; run the same command to resume")
        raise typer.Exit(130) from None
    bar.stop()
    console.print(f"{run.written} rows written ({run.errors} with errors), {run.skipped} already there, "
                  f"{run.episodes} episodes in {run.seconds:.1f} s -> {run.out}", highlight=False)
    if report:
        typer.echo(to_markdown(summarize(read_results(run.out, _warn))))
    if not run.complete:
        _error_summary(run)
        raise typer.Exit(EXIT_ERRORS)


def _warn(message: str) -> None:
    ui.warning(console, message)


def _error_summary(run: BenchRun) -> None:
    """The errors of a run: counts, then the first few rows' set, instance, method, seed and error."""
    parts = [f"{run.errors} episode row(s) of this run raised"] if run.errors else []
    if run.earlier_errors:
        parts.append(f"{run.earlier_errors} row(s) hold an error from an earlier run (--retry-errors runs them again)")
    ui.error(console, "; ".join(parts) + "; the table leaves them out")
    for row in run.failures:
        console.print(f"  {row.get('set')} #{row.get('instance')} {row.get('method')} seed {row.get('seed')}: "
                      f"{row.get('error')}", highlight=False)
    shown = len(run.failures)
    if shown < run.errors + run.earlier_errors:
        console.print(f"  ... and {run.errors + run.earlier_errors - shown} more (the 'error' field of the rows in "
                      f"{run.out})", highlight=False)
