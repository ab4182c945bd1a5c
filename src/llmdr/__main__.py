"""``python -m llmdr``: the same command line as the ``llmdr`` script."""

from llmdr.cli import main

main()
