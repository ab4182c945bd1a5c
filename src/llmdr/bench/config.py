"""The benchmark configuration: instance sets, methods, and a grid over their parameters.

A benchmark config (YAML, or built in code) names what to run; it decides every number
in the results and is recorded at the head of every results file::

    name: table3
    title: Hyperparameter analysis (paper Table 3)
    sets: [paper100/warehouse_64agents]      # specs or globs in the data directory
    policy: greedy                           # the policy behind "base"; default: learned (as llmdr run)
    seeds: [0]
    limit: null                              # first N instances of each set
    layout: params                           # report rows: map x agents ("map") or DWL x EPL ("params")
    methods:
      - base                                 # a method string ...
      - spec: base+llmdr(rules)              # ... or a mapping with parameter lists
        detection_window: [2, 4, 8]
        plan_length: [16]

Method strings: ``POLICY`` (the policy alone), ``POLICY+shield``, ``POLICY+llmdr`` or
``POLICY+llmdr(DETECTOR)`` and ``pibt``, where ``POLICY`` is ``base`` (the config's
``policy``) or a policy spec, and ``DETECTOR`` a detector spec written with spaces if
wished, e.g. ``base+llmdr(llm: model=gpt-4o, prompt=paper)``. A mapping may also give
``label``, ``method``, ``policy``, ``detector``, ``fallback`` (detector specs tried in
order when the detector cannot be built, e.g. no API key), ``detection_window``,
``plan_length`` (ints or lists) and ``max_steps``. Strings may hold ``${VAR}`` or
``${VAR:-default}``, read from the environment when the config is loaded.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import asdict, dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from llmdr.results import METHODS, RunConfig

BASE = "base"
DEFAULT_POLICY = "learned"  # the shipped model, as for ``llmdr run``
LAYOUTS = ("map", "params")
CONFIG_KEYS = frozenset({"name", "title", "sets", "policy", "seeds", "limit", "layout", "methods"})
METHOD_KEYS = frozenset(
    {"spec", "label", "method", "policy", "detector", "fallback", "detection_window", "plan_length", "max_steps"}
)
_METHOD_RE = re.compile(r"^(?P<base>[^()+]+?)\s*(?:\+\s*(?P<wrap>shield|llmdr)\s*(?:\((?P<det>.*)\))?)?$")
_VAR_RE = re.compile(r"\$\{(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?::-(?P<default>[^}]*))?\}")


class BenchConfigError(ValueError):
    """A benchmark config is malformed; the message names the key and the bad value."""


@dataclass(frozen=True)
class MethodSpec:
    """One column family of a table: a method, its policy and detector, and parameter lists.

    Attributes:
        label: the column name in reports, e.g. ``base+llmdr(rules)``.
        method: ``base``, ``llmdr``, ``shield`` or ``pibt`` (see :class:`~llmdr.results.RunConfig`).
        policy: the policy spec; ``None`` takes the config's ``policy``.
        detector: the detector spec (used by ``llmdr`` only).
        fallback: detector specs tried in order when ``detector`` cannot be built or reached.
        detection_window: DWL values to run (each with each ``plan_length``).
        plan_length: EPL values to run.
        max_steps: step limit; ``None`` takes each instance's.
    """

    label: str
    method: str
    policy: str | None = None
    detector: str = "rules"
    fallback: tuple[str, ...] = ()
    detection_window: tuple[int, ...] = (4,)
    plan_length: tuple[int, ...] = (16,)
    max_steps: int | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise BenchConfigError(f"method {self.label!r}: method must be one of {METHODS}, got {self.method!r}")
        for key in ("detection_window", "plan_length"):
            values = getattr(self, key)
            if not values or any(not isinstance(v, int) or v < 1 for v in values):
                raise BenchConfigError(f"method {self.label!r}: {key} must be positive integers, got {list(values)}")
        for dwl in self.detection_window:
            for epl in self.plan_length:
                if epl < dwl:
                    raise BenchConfigError(f"method {self.label!r}: plan_length {epl} < detection_window {dwl}")


@dataclass(frozen=True)
class BenchConfig:
    """A whole benchmark: instance sets x methods x parameter grid x seeds.

    Attributes:
        name: a short name, used for the default results file.
        sets: instance-set specs (paths, ``paper100/warehouse_64agents``, or globs such as
            ``paper100/random32_*``), in table order.
        methods: the methods, in column order.
        policy: the policy spec that ``base`` stands for (default: the shipped ``learned`` model).
        seeds: the seeds to run each episode with.
        limit: the first ``limit`` instances of each set (``None``: all).
        title: the table caption.
        layout: report layout, ``map`` (rows map x agents) or ``params`` (rows DWL x EPL).
    """

    name: str
    sets: tuple[str, ...]
    methods: tuple[MethodSpec, ...]
    policy: str = DEFAULT_POLICY
    seeds: tuple[int, ...] = (0,)
    limit: int | None = None
    title: str = ""
    layout: str = "map"

    def __post_init__(self) -> None:
        if not self.sets:
            raise BenchConfigError(f"config {self.name!r}: 'sets' is empty")
        if not self.methods:
            raise BenchConfigError(f"config {self.name!r}: 'methods' is empty")
        check_ints(self.seeds, f"config {self.name!r}: seeds")
        if self.limit is not None and (not isinstance(self.limit, int) or isinstance(self.limit, bool) or self.limit < 1):
            raise BenchConfigError(f"config {self.name!r}: limit must be an integer >= 1, got {self.limit!r}")
        if self.layout not in LAYOUTS:
            raise BenchConfigError(f"config {self.name!r}: layout must be one of {LAYOUTS}, got {self.layout!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def digest(self) -> str:
        """A short stable hash of the configuration."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]

    def with_overrides(self, **changes: Any) -> BenchConfig:
        """A copy with the given non-``None`` fields replaced (e.g. ``limit`` from the command line)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


@dataclass(frozen=True)
class Variant:
    """One column of the results: a method at one (DWL, EPL) point.

    Attributes:
        label: the column name; the method label, plus ``DWL=.. EPL=..`` when that label
            runs at several points.
        section: index of the method entry it comes from (a block of rows in ``params`` layout).
        spec: the method entry.
        detection_window: DWL.
        plan_length: EPL.
    """

    label: str
    section: int
    spec: MethodSpec
    detection_window: int
    plan_length: int

    def run_config(self, policy: str, seed: int) -> RunConfig:
        s = self.spec
        return RunConfig(s.method, s.policy or policy, s.detector, self.detection_window, self.plan_length, seed, s.max_steps)


def variants(config: BenchConfig) -> list[Variant]:
    """Every (method, DWL, EPL) column in order; a point listed twice under one label appears once."""
    points: dict[str, set[tuple[int, int]]] = {}
    for m in config.methods:
        points.setdefault(m.label, set()).update((d, e) for d in m.detection_window for e in m.plan_length)
    out: list[Variant] = []
    seen: set[str] = set()
    for i, m in enumerate(config.methods):
        for d in m.detection_window:
            for e in m.plan_length:
                label = m.label if len(points[m.label]) == 1 else f"{m.label} DWL={d} EPL={e}"
                if label not in seen:
                    seen.add(label)
                    out.append(Variant(label, i, m, d, e))
    return out


# -- parsing --------------------------------------------------------------------------------
def normalise_spec(text: str) -> str:
    """``llm: model=x, prompt=y`` -> ``llm:model=x,prompt=y`` (spaces around separators dropped)."""
    kind, sep, args = text.strip().partition(":")
    if not sep:
        return kind.strip()
    return f"{kind.strip()}:{','.join(p.strip() for p in args.split(',') if p.strip())}"


def parse_method(text: str) -> MethodSpec:
    """A :class:`MethodSpec` from a method string such as ``base+llmdr(rules)`` (see the module docstring)."""
    m = _METHOD_RE.match(text.strip())
    if m is None:
        raise BenchConfigError(f"cannot read method {text!r}; expected e.g. base, base+shield, base+llmdr(rules), pibt")
    base, wrap, det = m.group("base").strip(), m.group("wrap"), m.group("det")
    if base in ("llmdr", "shield") and wrap is None:
        base, wrap = BASE, base
    if base == "pibt":
        if wrap is not None:
            raise BenchConfigError(f"method {text!r}: pibt runs without a policy, it takes no '+{wrap}'")
        return MethodSpec(label="pibt", method="pibt")
    policy = None if base == BASE else normalise_spec(base)
    detector = normalise_spec(det) if det and det.strip() else "rules"
    method = wrap or "base"
    return MethodSpec(label=_label(base, wrap, detector), method=method, policy=policy, detector=detector)


def _label(base: str, wrap: str | None, detector: str) -> str:
    if wrap is None:
        return base
    if wrap == "shield":
        return f"{base}+shield"
    kind, _, args = detector.partition(":")
    return f"{base}+llmdr({kind}: {args.replace(',', ', ')})" if args else f"{base}+llmdr({kind})"


def split_methods(text: str) -> list[str]:
    """Split ``base,base+llmdr(llm: a=1, b=2)`` on the commas outside parentheses."""
    parts: list[str] = []
    depth, start = 0, 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts if p.strip()]


def expand_vars(value: Any) -> Any:
    """Replace ``${VAR}`` / ``${VAR:-default}`` in every string of a parsed YAML document."""
    if isinstance(value, str):
        return _VAR_RE.sub(lambda m: os.environ.get(m.group("name")) or (m.group("default") or ""), value)
    if isinstance(value, list):
        return [expand_vars(v) for v in value]
    if isinstance(value, dict):
        return {k: expand_vars(v) for k, v in value.items()}
    return value


def check_ints(values: Any, where: str) -> tuple[int, ...]:
    """``values`` as a tuple, after checking it is a non-empty list or tuple of distinct integers.

    Args:
        values: the list or tuple to check.
        where: what it is, for the message (``seeds``, ``methods[0].plan_length``).

    Returns:
        The integers, in order.

    Raises:
        BenchConfigError: not a list or tuple, empty, an item that is not an ``int`` (a bool,
            float or string), or an integer listed twice; the message names the bad value.
    """
    if not isinstance(values, list | tuple):
        raise BenchConfigError(f"{where} must be a list of integers, got {values!r}")
    if not values:
        raise BenchConfigError(f"{where} is empty; give at least one integer")
    bad = [v for v in values if not isinstance(v, int) or isinstance(v, bool)]
    if bad:
        raise BenchConfigError(f"{where} must be integers, got {bad[0]!r} ({type(bad[0]).__name__}) in {list(values)}")
    twice = sorted({v for v in values if values.count(v) > 1})
    if twice:
        raise BenchConfigError(f"{where} lists {', '.join(map(str, twice))} more than once: {list(values)}")
    return tuple(values)


def _int_tuple(value: Any, where: str) -> tuple[int, ...]:
    """An integer or a list of integers from a document, checked by :func:`check_ints`."""
    return check_ints(value if isinstance(value, list) else [value], where)


def method_from_dict(doc: Any, where: str) -> MethodSpec:
    """A :class:`MethodSpec` from a method string or mapping (``where`` names it in errors)."""
    if isinstance(doc, str):
        return parse_method(doc)
    if not isinstance(doc, dict):
        raise BenchConfigError(f"{where}: expected a method string or a mapping, got {doc!r}")
    unknown = set(doc) - METHOD_KEYS
    if unknown:
        raise BenchConfigError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(METHOD_KEYS)}")
    base = parse_method(doc["spec"]) if "spec" in doc else None
    changes: dict[str, Any] = {k: doc[k] for k in ("label", "method", "policy", "max_steps") if k in doc}
    if "detector" in doc:
        changes["detector"] = normalise_spec(str(doc["detector"]))
    if "fallback" in doc:
        fb = doc["fallback"] if isinstance(doc["fallback"], list) else [doc["fallback"]]
        changes["fallback"] = tuple(normalise_spec(str(s)) for s in fb)
    for key in ("detection_window", "plan_length"):
        if key in doc:
            changes[key] = _int_tuple(doc[key], f"{where}.{key}")
    if base is None:
        if "method" not in doc:
            raise BenchConfigError(f"{where}: give 'spec' (e.g. base+llmdr(rules)) or 'method'")
        method = str(doc["method"])
        changes.setdefault("label", method if method != "llmdr" else f"{BASE}+llmdr")
        return MethodSpec(**changes)
    return replace(base, **changes)


def config_from_dict(doc: Any, default_name: str = "bench") -> BenchConfig:
    """A validated :class:`BenchConfig` from a parsed YAML/JSON document."""
    if not isinstance(doc, dict):
        raise BenchConfigError(f"a benchmark config is a mapping, got {type(doc).__name__}")
    unknown = set(doc) - CONFIG_KEYS
    if unknown:
        raise BenchConfigError(f"unknown key(s) {sorted(unknown)}; known: {sorted(CONFIG_KEYS)}")
    doc = expand_vars(doc)
    sets = doc.get("sets") or []
    if isinstance(sets, str):
        sets = [sets]
    methods = doc.get("methods") or []
    if not isinstance(methods, list):
        raise BenchConfigError(f"'methods' must be a list, got {methods!r}")
    kwargs: dict[str, Any] = {
        "name": str(doc.get("name", default_name)),
        "sets": tuple(str(s) for s in sets),
        "methods": tuple(method_from_dict(m, f"methods[{i}]") for i, m in enumerate(methods)),
        "seeds": _int_tuple(doc.get("seeds", [0]), "seeds"),
        "limit": doc.get("limit"),
        "title": str(doc.get("title", "")),
        "layout": str(doc.get("layout", "map")),
    }
    if doc.get("policy") not in (None, "default"):
        kwargs["policy"] = normalise_spec(str(doc["policy"]))
    return _checked(BenchConfig(**kwargs))


def _checked(config: BenchConfig) -> BenchConfig:
    """``config``, after checking that each label names one method."""
    runs: dict[str, tuple[Any, ...]] = {}
    for v in variants(config):
        key = (v.spec.method, v.spec.policy, v.spec.detector, v.spec.fallback, v.spec.max_steps)
        if runs.setdefault(v.spec.label, key) != key:
            raise BenchConfigError(f"two methods are labelled {v.spec.label!r} but differ; give each its own 'label'")
    return config


# -- files ----------------------------------------------------------------------------------
def shipped_configs() -> list[str]:
    """Names of the configs shipped with llmdr (``table1``, ``table2``, ...)."""
    root = resources.files("llmdr") / "configs"
    return sorted(p.name[: -len(".yaml")] for p in root.iterdir() if p.name.endswith(".yaml"))


def load_bench_config(spec: str | Path) -> BenchConfig:
    """A config from a YAML file path or the name of a shipped config (``table2``).

    Raises:
        FileNotFoundError: neither a file nor a shipped name; the message lists the shipped names.
        BenchConfigError: the document is malformed.
    """
    p = Path(spec)
    if p.is_file():
        text, name = p.read_text(), p.stem
    else:
        res = resources.files("llmdr") / "configs" / f"{spec}.yaml"
        if not res.is_file():
            raise FileNotFoundError(f"no config file {spec!r} and no shipped config of that name; shipped: {shipped_configs()}")
        text, name = res.read_text(), str(spec)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BenchConfigError(f"{spec}: invalid YAML ({exc})") from None
    return config_from_dict(doc, default_name=name)


def config_from_flags(
    sets: list[str], methods: str, policy: str | None = None, limit: int | None = None,
    seeds: list[int] | None = None, name: str = "bench",
) -> BenchConfig:
    """The config that ``llmdr bench --instances ... --methods ...`` describes."""
    kwargs: dict[str, Any] = {
        "name": name,
        "sets": tuple(sets),
        "methods": tuple(parse_method(m) for m in split_methods(methods)),
        "limit": limit,
        "seeds": (0,) if seeds is None else check_ints(seeds, "--seed"),
    }
    if policy is not None:
        kwargs["policy"] = normalise_spec(policy)
    return _checked(BenchConfig(**kwargs))
