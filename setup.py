"""Build the optional compiled LaCAM search (``llmdr._lacam``); everything else is in pyproject.toml.

The extension is optional: without a C compiler the install still succeeds and
``llmdr.lacam`` runs its pure-Python search instead (same algorithm, about 100x slower).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("llmdr._lacam", ["src/llmdr/_lacam.c"], optional=True, extra_compile_args=["-O2"])])
