"""Bridges to other MAPF tool chains. Each submodule imports its tool lazily: importing llmdr
(or this package) never needs them.

* :mod:`llmdr.integrations.pogema`: POGEMA configs, observations, policies and benchmark
  instances (``pip install 'llmdr[pogema]'``).
"""
