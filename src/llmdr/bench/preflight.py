"""Before a run: check that each policy can be built, and each method's detector built and
answering, else fall back.

A method may list ``fallback`` detector specs (the shipped ``table2`` config falls back
from a hosted model to a local endpoint to the rule engine). The first spec that can be
built, and whose endpoint answers (a detector with a ``check()`` method, such as the LLM
detector, is asked one tiny question: a real request, not only a connection), is used; the
reason for each skipped spec is kept and reported with the results. A method whose
detector does not answer and that lists no fallback stops the run before it starts (an
LLM spec with ``preflight=false`` skips the question: its own fallback then decides while
the endpoint is down). A policy that cannot be built (a missing model file or checkpoint)
stops the run too. Policies and detectors are built here only to be checked and dropped at
once: the workers build their own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from llmdr.bench.config import BenchConfig, MethodSpec
from llmdr.registry import make_detector, make_policy, method_needs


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


def detector_problem(spec: str) -> str | None:
    """Why a detector spec cannot be used, or ``None``: unknown kind, missing key or package,
    an endpoint that does not answer."""
    try:
        built = make_detector(spec)
    except Exception as exc:  # any failure to build means "cannot use"; the message is kept
        return f"{type(exc).__name__}: {exc}"
    return _checked(built)


def _checked(built: object) -> str | None:
    """Run ``built.check()`` if it has one, then close it; why the check failed, or ``None``."""
    check = getattr(built, "check", None)
    try:
        if callable(check):
            check()
    except Exception as exc:  # the detector's own typed error; its message says why
        return f"{exc}"
    finally:
        _close(built)
    return None


def _close(built: object) -> None:
    close = getattr(built, "close", None)
    if callable(close):
        close()


def policy_problem(spec: str) -> str | None:
    """Why a policy spec cannot be built, or ``None``."""
    return build_problem(make_policy, spec)


def build_problem(make: Callable[[str], object], spec: str) -> str | None:
    """Build an object from ``spec`` and close it again; why that failed, or ``None``."""
    try:
        built = make(spec)
    except Exception as exc:  # any failure to build means "cannot use"; the message is kept
        return f"{type(exc).__name__}: {exc}"
    _close(built)
    return None


def check_policies(config: BenchConfig) -> None:
    """Raise ``ValueError`` naming every method whose policy cannot be built."""
    specs: dict[str, list[str]] = {}
    for m in config.methods:
        if method_needs(m.method).policy:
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
        if not method_needs(m.method).detector:
            methods.append(m)
            continue
        if m.label not in choices:
            choices[m.label] = choose_detector(m)
        methods.append(replace(m, detector=choices[m.label].used, fallback=()))
    return replace(config, methods=tuple(methods)), choices
