"""``llmdr version``."""

from __future__ import annotations

import llmdr
from llmdr.ui import make_console


def version() -> None:
    """Print the llmdr version."""
    make_console().print(llmdr.__version__)
