"""Terminal output for the command line: every text is printed literally.

Rich markup is never parsed: a path, a model reply or an install hint such as
``pip install 'llmdr[llm]'`` is printed exactly as it is. Styled labels (``error:``,
``warning:``) are added as separate text spans instead of markup.
"""

from __future__ import annotations

from rich.console import Console
from rich.text import Text


def make_console(stderr: bool = False) -> Console:
    """A console that prints text literally (no markup, no automatic highlighting)."""
    return Console(stderr=stderr, markup=False, highlight=False)


def labelled(label: str, style: str, text: object) -> Text:
    """``label`` in ``style``, a space, then ``text`` printed literally."""
    return Text.assemble((label, style), " ", str(text))


def error(console: Console, text: object) -> None:
    """``error: TEXT`` (label in red)."""
    console.print(labelled("error:", "red", text), soft_wrap=True)


def warning(console: Console, text: object) -> None:
    """``warning: TEXT`` (label in yellow)."""
    console.print(labelled("warning:", "yellow", text), soft_wrap=True)


def note(console: Console, text: object) -> None:
    """``note: TEXT`` (label in yellow)."""
    console.print(labelled("note:", "yellow", text), soft_wrap=True)
