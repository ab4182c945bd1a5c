"""The ``llmdr`` command line: one module per command, each calling only the public API.

Layout::

    cli/__init__.py   make_app(): every command registered here, explicitly; main()
    cli/options.py    option groups: dataclasses flattened into a command's options
    cli/run.py        llmdr run (InstanceOptions, LoopOptions, OutputOptions)
    cli/llm.py        llmdr llm check / fake-server, and run's LlmOptions
    cli/validate.py   llmdr validate
    cli/bench.py      llmdr bench
    cli/report.py     llmdr report
    cli/render.py     llmdr render
    cli/train.py      llmdr train
    cli/version.py    llmdr version
    cli/pogema.py     llmdr pogema export (the pogema extra)
    cli/convert.py    llmdr convert primal (PRIMAL's TF1 checkpoint; the tf extra)

The command modules define plain functions; nothing is registered when they are imported.
"""

from __future__ import annotations

from typing import Any

import typer

from llmdr.cli import bench, convert, llm, pogema, render, report, run, train, validate, version

HELP = "LLM-driven deadlock detection and resolution for learned MAPF policies."


def make_app() -> typer.Typer:
    """The ``llmdr`` application with every command registered."""
    app = typer.Typer(help=HELP, no_args_is_help=True, rich_markup_mode=None)
    app.command("run")(run.run)
    app.command("validate")(validate.validate)
    app.command("version")(version.version)
    app.command("bench")(bench.bench)
    app.command("report")(report.report)
    app.command("render")(render.render)
    app.command("train")(train.train)
    app.add_typer(make_llm_app(), name="llm")
    app.add_typer(_sub_app(pogema.HELP, {"export": pogema.export}), name="pogema")
    app.add_typer(_sub_app(convert.HELP, {"primal": convert.primal}), name="convert")
    return app


def make_llm_app() -> typer.Typer:
    """``llmdr llm``: check an endpoint, serve a fake one."""
    llm_app = typer.Typer(help=llm.HELP, no_args_is_help=True, rich_markup_mode=None)
    llm_app.command("check")(llm.check)
    llm_app.command("fake-server")(llm.fake_server)
    return llm_app


def _sub_app(help_text: str, commands: dict[str, Any]) -> typer.Typer:
    """A command group: ``commands`` (name -> function) under one name."""
    sub = typer.Typer(help=help_text, no_args_is_help=True, rich_markup_mode=None)
    for name, func in commands.items():
        sub.command(name)(func)
    return sub


app = make_app()


def main() -> None:
    """Entry point of the ``llmdr`` script and of ``python -m llmdr``."""
    app()


__all__ = ["app", "main", "make_app"]
