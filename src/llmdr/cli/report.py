"""``llmdr report``: tables, LLM totals and plots from a results file written by ``llmdr bench``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import typer

from llmdr import ui
from llmdr.bench import plot_summary, read_results, summarize, to_csv, to_latex, to_markdown, write_tables
from llmdr.outputs import OutputPathError, check_output_path
from llmdr.ui import make_console

console = make_console(stderr=True)
FORMATS = ("markdown", "csv", "latex")
TABLE_SUFFIXES = (".md", ".csv", ".tex")
PLOT_SUFFIXES = (".png", ".svg")


def report(
    results: Annotated[Path, typer.Argument(help="results JSONL written by llmdr bench")],
    fmt: Annotated[str, typer.Option("--format", help="what to print: markdown, csv or latex")] = "markdown",
    out_dir: Annotated[Path | None, typer.Option(help="write results.md/.csv/.tex and the plots here")] = None,
    plots: Annotated[bool, typer.Option(help="with --out-dir: SR and EL plots (PNG, SVG; pip install 'llmdr[plot]')")] = True,
    layout: Annotated[str, typer.Option(help="auto (the config's), map (rows map x agents) or params (rows DWL x EPL)")] = "auto",
    title: Annotated[str | None, typer.Option(help="table caption (default: the config's title)")] = None,
    stem: Annotated[str, typer.Option(help="file name stem in --out-dir")] = "results",
) -> None:
    """Tables (paper layout, best in bold, lower bound column), LLM totals and plots from a results file."""
    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {FORMATS}, got {fmt!r}")
    if layout not in ("auto", "map", "params"):
        raise typer.BadParameter(f"--layout must be auto, map or params, got {layout!r}")
    if not results.is_file():
        ui.error(console, f"no results file {results}")
        raise typer.Exit(2)
    if out_dir is not None:
        try:
            check_out_dir(out_dir, stem, plots)
        except OutputPathError as exc:
            ui.error(console, f"{exc}")
            raise typer.Exit(2) from None
    summary = summarize(read_results(results, _warn), layout, title)
    if not summary.rows:
        ui.error(console, f"{results} holds no episodes")
        raise typer.Exit(1)
    typer.echo({"markdown": to_markdown, "csv": to_csv, "latex": to_latex}[fmt](summary), nl=False)
    if out_dir is None:
        return
    written = write_tables(summary, out_dir, stem)
    if plots:
        try:
            written += plot_summary(summary, out_dir, stem)
        except ImportError as exc:
            console.print(ui.labelled("no plots:", "yellow", f"{exc}"))
    console.print("wrote " + ", ".join(str(p) for p in written), highlight=False)


def check_out_dir(out_dir: Path, stem: str, plots: bool) -> list[Path]:
    """Check that ``llmdr report --out-dir`` can write each of its files (before anything is read).

    Args:
        out_dir: the folder (created later if missing).
        stem: the file name stem.
        plots: whether the plot files will be written too.

    Returns:
        The files that will be written.

    Raises:
        OutputPathError: ``out_dir`` is a file, or a file in it cannot be written.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputPathError(f"--out-dir {out_dir} is a file; give a folder")
    suffixes: Sequence[str] = (*TABLE_SUFFIXES, *PLOT_SUFFIXES) if plots else TABLE_SUFFIXES
    return [check_output_path(out_dir / f"{stem}{ext}", (ext,), "--out-dir") for ext in suffixes]


def _warn(message: str) -> None:
    ui.warning(console, message)
