"""Benchmarks as a user runs them: configs, parallel resumable runs, results files, reports.

``llmdr bench`` and ``llmdr report`` call only what this package exports.
"""

from llmdr.bench.config import (
    BenchConfig,
    BenchConfigError,
    MethodSpec,
    Variant,
    config_from_dict,
    config_from_flags,
    load_bench_config,
    parse_method,
    shipped_configs,
    split_methods,
    variants,
)
from llmdr.bench.execute import BenchRun, default_workers, make_plan, run_bench
from llmdr.bench.plan import Plan
from llmdr.bench.plots import plot_summary
from llmdr.bench.preflight import DetectorChoice, resolve_detectors
from llmdr.bench.report import Summary, summarize, to_csv, to_latex, to_markdown, write_tables
from llmdr.bench.store import MalformedRowWarning, Results, ResultsLock, ResultsLockedError, read_results

__all__ = [
    "BenchConfig", "BenchConfigError", "BenchRun", "DetectorChoice", "MalformedRowWarning", "MethodSpec", "Plan",
    "Results", "ResultsLock", "ResultsLockedError", "Summary",
    "Variant", "config_from_dict", "config_from_flags", "default_workers", "load_bench_config", "make_plan",
    "parse_method", "plot_summary", "read_results", "resolve_detectors", "run_bench", "shipped_configs",
    "split_methods", "summarize", "to_csv", "to_latex", "to_markdown", "variants", "write_tables",
]
