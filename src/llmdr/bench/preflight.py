"""Before a run: check that each policy can be built, and each method's detector built and
reached, else fall back.

A method may list ``fallback`` detector specs (the shipped ``table2`` config falls back
from a hosted model to a local endpoint to the rule engine). The first spec that can be
built, and whose ``base_url`` (if it names one) accepts a connection, is used; the
reason for each skipped spec is kept and reported with the results. A policy that cannot
be built (a missing model file or checkpoint) stops the run before it starts. Policies and
detectors are built here only to be checked and dropped at once: the workers build their own.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass, replace
from urllib.parse import urlparse

from llmdr.bench.config import BenchConfig, MethodSpec
from llmdr.factory import make_detector, make_policy, parse_options

CONNECT_TIMEOUT = 1.5  # seconds


@dataclass(frozen=True)
class DetectorChoice:
    """The detector a method will run with.

    Attributes:
        requested: the method's own detector spec.
        used: the spec that passed the checks.
        note: why ``used`` differs from ``requested`` (``""`` when they are the same).
    """

    requested: str
    used: str
    note: str = ""


def endpoint_problem(spec: str) -> str | None:
    """Why the ``base_url`` option of a detector spec cannot be reached, or ``None``."""
    _, _, arg = spec.partition(":")
    try:
        url = parse_options(arg).get("base_url") if arg else None
    except ValueError:
        return None
    if not url:
        return None
    parsed = urlparse(str(url))
    host = parsed.hostname
    port = parsed.port or (443 if parsed.scheme == "https" else 80)
    if host is None:
        return f"base_url {url!r} names no host"
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
            return None
    except OSError as exc:
        return f"no server at {url} ({exc.strerror or exc})"


def detector_problem(spec: str) -> str | None:
    """Why a detector spec cannot be used, or ``None``: unknown kind, missing key or package,
    unreachable endpoint."""
    problem = endpoint_problem(spec)
    if problem:
        return problem
    return build_problem(make_detector, spec)


def policy_problem(spec: str) -> str | None:
    """Why a policy spec cannot be built, or ``None``."""
    return build_problem(make_policy, spec)


def build_problem(make: Callable[[str], object], spec: str) -> str | None:
    """Build an object from ``spec`` and close it again; why that failed, or ``None``."""
    try:
        built = make(spec)
    except Exception as exc:  # any failure to build means "cannot use"; the message is kept
        return f"{type(exc).__name__}: {exc}"
    close = getattr(built, "close", None)
    if callable(close):
        close()
    return None


def check_policies(config: BenchConfig) -> None:
    """Raise ``ValueError`` naming every method whose policy cannot be built."""
    specs: dict[str, list[str]] = {}
    for m in config.methods:
        if m.method != "pibt":
            specs.setdefault(m.policy or config.policy, []).append(m.label)
    problems = [f"{', '.join(labels)}: policy {spec!r}: {problem}"
                for spec, labels in specs.items() if (problem := policy_problem(spec))]
    if problems:
        raise ValueError("cannot build the policy of " + "; ".join(problems))


def choose_detector(method: MethodSpec) -> DetectorChoice:
    """The first usable spec of ``method.detector`` then ``method.fallback``.

    Raises:
        ValueError: none is usable; the message gives each spec's problem.
    """
    problems: list[str] = []
    for spec in (method.detector, *method.fallback):
        problem = detector_problem(spec)
        if problem is None:
            note = "" if spec == method.detector else f"{method.detector} unavailable ({problems[0]}); using {spec}"
            if len(problems) > 1:
                note += "; also skipped: " + "; ".join(problems[1:])
            return DetectorChoice(method.detector, spec, note)
        problems.append(f"{spec}: {problem}" if problems else problem)
    raise ValueError(f"method {method.label!r}: no usable detector: " + "; ".join(problems))


def resolve_detectors(config: BenchConfig) -> tuple[BenchConfig, dict[str, DetectorChoice]]:
    """The config with every ``llmdr`` method's detector replaced by the one that will run,
    and the choice made per method label."""
    choices: dict[str, DetectorChoice] = {}
    methods = []
    for m in config.methods:
        if m.method != "llmdr":
            methods.append(m)
            continue
        if m.label not in choices:
            choices[m.label] = choose_detector(m)
        methods.append(replace(m, detector=choices[m.label].used, fallback=()))
    return replace(config, methods=tuple(methods)), choices
