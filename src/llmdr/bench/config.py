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
``POLICY+llmdr(DETECTOR)``, ``pibt`` and ``lacam`` (with options ``lacam:time=2,refine=1`` or, as
labelled, ``lacam(time=2, refine=1)``; the latter also inside ``--methods``), where ``POLICY`` is ``base`` (the config's
``policy``) or a policy spec, and ``DETECTOR`` a detector spec written with spaces if
wished, e.g. ``base+llmdr(llm: model=gpt-4o, prompt=paper)``. A mapping may also give
``label``, ``method``, ``policy``, ``detector``, ``fallback`` (detector specs tried in
order when the detector cannot be built, e.g. no API key), ``detection_window``,
``plan_length`` (ints or lists) and ``max_steps``. Strings may hold ``${VAR}`` or
``${VAR:-default}``, read from the environment when the config is loaded.

The LLMDR loop's settings (``llmdr`` methods only): ``paper: true`` runs exactly the paper's
loop (:data:`~llmdr.results.PAPER_SETTINGS`: no early replan, EPL-long resolutions, the lead
on a plain shortest path, no escalation), and each of ``early_replan``, ``resolve_steps``,
``block_cost``, ``escalate`` and ``memory`` given overrides it (without ``paper``, the
:class:`~llmdr.results.RunConfig` defaults: every extension on)::

      - spec: base+llmdr(rules)
        paper: true
        early_replan: true                   # the paper's loop plus one extension

Unless a ``label`` is given, the label says so after a ``;``: ``base+llmdr(rules; paper)``,
``base+llmdr(rules; paper+early_replan)``, ``base+llmdr(rules; resolve_steps=8)``; the same
text works as a method string (``--methods "base+llmdr(rules; paper)"``).

Generated sets: an entry of ``sets`` may be a mapping that generates its instances
(seeded, so every run and every worker gets the same ones) instead of naming a file::

    sets:
      - generate: warehouse-10-20-10-2-1     # the map (see below)
        agents: [128, 256, 512]              # one set per team size
        instances: 10                        # K instances per set (default 10)
        seed: 0                              # instance i is drawn with seed S + i (default 0)
        max_steps: 512                       # default: max(256, 2 * (height + width))

or the equivalent one-set string, also accepted by ``--instances``:
``generate:map=random-256-256-0.2,agents=256,instances=10,seed=0,max_steps=1024``. Each
mapping becomes one such string per team size (its canonical form, the set's id in
results). The map is ``random-H-W-D`` (a fresh :func:`~llmdr.generators.random_map` per
instance: H x W, obstacle density D, a fraction written with a point, map seed S + i),
``warehouse-A-B-C-D-E`` (:func:`~llmdr.generators.warehouse_map`; ``warehouse-10-20-10-2-1``
is cell for cell the paper's ``maps/warehouse-10-20-10-2-1.map``, so no data directory is
needed), or any other name, read from ``<data>/maps/NAME.map``. Starts and goals come from
:func:`~llmdr.generators.random_instance` (distinct starts, distinct goals, each goal
reachable) with seed S + i. Unknown keys, a non-positive count and a malformed map name are
:class:`BenchConfigError` naming the entry.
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

from llmdr.results import PAPER_SETTINGS, SEMANTICS, RunConfig, check_method, method_spec_label
from llmdr.specs import SpecError, format_options, format_spec, parse_options, split_spec

BASE = "base"
DEFAULT_POLICY = "learned"  # the shipped model, as for ``llmdr run``
LAYOUTS = ("map", "params")
CONFIG_KEYS = frozenset({"name", "title", "sets", "policy", "seeds", "limit", "layout", "methods", "semantics"})
LOOP_KEYS = ("early_replan", "resolve_steps", "block_cost", "escalate", "memory", "complete", "pace")
"""The LLMDR loop's settings a method may set (with or without ``paper``)."""
LOOP_KINDS: dict[str, type] = {
    "early_replan": bool, "resolve_steps": int, "block_cost": float, "escalate": bool, "memory": int, "complete": bool, "pace": bool,
}
METHOD_KEYS = frozenset(
    {"spec", "label", "method", "policy", "detector", "fallback", "detection_window", "plan_length", "max_steps",
     "paper", *LOOP_KEYS}
)
_METHOD_RE = re.compile(r"^(?P<base>[^()+]+?)\s*(?:\+\s*(?P<wrap>shield|llmdr)\s*(?:\((?P<det>.*)\))?)?$")
_LACAM_RE = re.compile(r"^lacam\s*(?:\((?P<paren>[^()]*)\)|:(?P<colon>.*))?$")
_VAR_RE = re.compile(r"\$\{(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?::-(?P<default>[^}]*))?\}")
GENERATE = "generate"
GENERATE_KEYS = frozenset({GENERATE, "agents", "instances", "seed", "max_steps"})
DEFAULT_GENERATED_INSTANCES = 10
RANDOM_MAP_RE = re.compile(r"^random-(?P<h>\d+)-(?P<w>\d+)-(?P<d>0?\.\d+)$")
_MAP_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


class BenchConfigError(ValueError):
    """A benchmark config is malformed; the message names the key and the bad value."""


@dataclass(frozen=True)
class GeneratedSet:
    """A set of seeded generated instances (see the module docstring's *Generated sets*).

    Attributes:
        map: ``random-H-W-D``, ``warehouse-A-B-C-D-E`` or a map name in ``<data>/maps``.
        agents: agents per instance.
        instances: K, the number of instances.
        seed: instance ``i`` is drawn with seed ``seed + i``.
        max_steps: the step limit; ``None``: ``max(256, 2 * (height + width))``.
    """

    map: str
    agents: int
    instances: int = DEFAULT_GENERATED_INSTANCES
    seed: int = 0
    max_steps: int | None = None

    def __post_init__(self) -> None:
        where = f"generated set {self.map!r}"
        if not isinstance(self.map, str) or not _MAP_NAME_RE.match(self.map):
            raise BenchConfigError(f"generated set: map must be a map name such as random-256-256-0.2, got {self.map!r}")
        if self.map.startswith("random-") and "." in self.map and not RANDOM_MAP_RE.match(self.map):
            raise BenchConfigError(f"{where}: random map names look like random-256-256-0.2 (height, width, "
                                   f"an obstacle density in [0, 1))")
        for key in ("agents", "instances", "seed", "max_steps"):
            value = getattr(self, key)
            low = 0 if key == "seed" else 1
            if value is None and key == "max_steps":
                continue
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise BenchConfigError(f"{where}: {key} must be an integer >= {low}, got {value!r}")

    @property
    def spec(self) -> str:
        """The canonical one-set string, e.g. ``generate:map=random-256-256-0.2,agents=256,instances=10,seed=0``."""
        return format_spec(GENERATE, {"map": self.map, "agents": self.agents, "instances": self.instances,
                                      "seed": self.seed, "max_steps": self.max_steps})

    @property
    def name(self) -> str:
        """The set's name, ``MAP_Nagents`` (reports read the map and the team size from it)."""
        return f"{self.map}_{self.agents}agents"


def is_generated(spec: str) -> bool:
    """Whether a set spec is a generated set (``generate:...``) rather than a file, name or glob."""
    return split_spec(spec)[0] == GENERATE and ":" in spec


def parse_generated(spec: str) -> GeneratedSet:
    """The :class:`GeneratedSet` of a ``generate:map=...,agents=...`` string.

    Raises:
        BenchConfigError: not of that form, an unknown or missing key, or a bad value.
    """
    kind, arg = split_spec(spec)
    if kind != GENERATE:
        raise BenchConfigError(f"not a generated set: {spec!r}; expected generate:map=NAME,agents=N,...")
    try:
        options = parse_options(arg)
    except SpecError as exc:
        raise BenchConfigError(f"generated set {spec!r}: {exc}") from None
    return _generated(options, f"generated set {spec!r}", map_key="map")[0]


def generated_from_dict(doc: dict[str, Any], where: str) -> list[GeneratedSet]:
    """The sets of one ``generate:`` mapping of ``sets``, one per ``agents`` value (``where`` names it)."""
    return _generated(doc, where, map_key=GENERATE)


def _generated(doc: dict[str, Any], where: str, map_key: str) -> list[GeneratedSet]:
    """Sets from the keys of a mapping or a string form, whose map key is ``map_key``."""
    known = (GENERATE_KEYS - {GENERATE}) | {map_key}
    unknown = set(doc) - known
    if unknown:
        raise BenchConfigError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
    missing = [k for k in (map_key, "agents") if doc.get(k) is None]
    if missing:
        raise BenchConfigError(f"{where}: missing {' and '.join(missing)} (e.g. {map_key}: random-256-256-0.2, agents: 256)")
    extra = {k: doc[k] for k in ("instances", "seed", "max_steps") if k in doc}
    agents = _int_tuple(doc["agents"], f"{where}.agents")
    return [GeneratedSet(str(doc[map_key]), n, **extra) for n in agents]


@dataclass(frozen=True)
class MethodSpec:
    """One column family of a table: a method, its policy and detector, and parameter lists.

    Attributes:
        label: the column name in reports, e.g. ``base+llmdr(rules)``.
        method: ``base``, ``llmdr``, ``shield``, ``pibt`` or ``lacam`` (a spec with options, e.g.
            ``lacam:time=2``; see :class:`~llmdr.results.RunConfig`).
        policy: the policy spec; ``None`` takes the config's ``policy``.
        detector: the detector spec (used by ``llmdr`` only).
        fallback: detector specs tried in order when ``detector`` cannot be built or reached.
        detection_window: DWL values to run (each with each ``plan_length``).
        plan_length: EPL values to run.
        max_steps: step limit; ``None`` takes each instance's.
        paper: start from the paper's loop (:data:`~llmdr.results.PAPER_SETTINGS`) instead of
            :class:`~llmdr.results.RunConfig`'s defaults.
        settings: ``(key, value)`` pairs of :data:`LOOP_KEYS` given explicitly, sorted by key;
            they override both.
    """

    label: str
    method: str
    policy: str | None = None
    detector: str = "rules"
    fallback: tuple[str, ...] = ()
    detection_window: tuple[int, ...] = (4,)
    plan_length: tuple[int, ...] = (16,)
    max_steps: int | None = None
    paper: bool = False
    settings: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        try:
            check_method(self.method)
        except ValueError as exc:
            raise BenchConfigError(f"method {self.label!r}: {exc}") from None
        check_loop_settings(self)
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
        sets: instance-set specs (paths, ``paper100/warehouse_64agents``, globs such as
            ``paper100/random32_*``, or generated sets ``generate:map=...,agents=...``), in table order.
        methods: the methods, in column order.
        policy: the policy spec that ``base`` stands for (default: the shipped ``learned`` model).
        seeds: the seeds to run each episode with.
        limit: the first ``limit`` instances of each set (``None``: all).
        title: the table caption.
        layout: report layout, ``map`` (rows map x agents) or ``params`` (rows DWL x EPL).
        semantics: the environment's step rules of every episode (``dhc``, the paper's, or
            ``pogema``; see :class:`~llmdr.results.RunConfig`).
    """

    name: str
    sets: tuple[str, ...]
    methods: tuple[MethodSpec, ...]
    policy: str = DEFAULT_POLICY
    seeds: tuple[int, ...] = (0,)
    limit: int | None = None
    title: str = ""
    layout: str = "map"
    semantics: str = "dhc"

    def __post_init__(self) -> None:
        if not self.sets:
            raise BenchConfigError(f"config {self.name!r}: 'sets' is empty")
        for spec in self.sets:
            if is_generated(spec):
                parse_generated(spec)
        if not self.methods:
            raise BenchConfigError(f"config {self.name!r}: 'methods' is empty")
        check_ints(self.seeds, f"config {self.name!r}: seeds")
        if self.limit is not None and (not isinstance(self.limit, int) or isinstance(self.limit, bool) or self.limit < 1):
            raise BenchConfigError(f"config {self.name!r}: limit must be an integer >= 1, got {self.limit!r}")
        if self.layout not in LAYOUTS:
            raise BenchConfigError(f"config {self.name!r}: layout must be one of {LAYOUTS}, got {self.layout!r}")
        if self.semantics not in SEMANTICS:
            raise BenchConfigError(f"config {self.name!r}: semantics must be one of {SEMANTICS}, got {self.semantics!r}")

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

    def run_config(self, policy: str, seed: int, semantics: str = "dhc") -> RunConfig:
        """The episode settings of this column for ``policy`` (the config's), ``seed`` and ``semantics``."""
        s = self.spec
        return RunConfig(s.method, s.policy or policy, s.detector, self.detection_window, self.plan_length, seed,
                         s.max_steps, **loop_settings(s), semantics=semantics)


def loop_settings(spec: MethodSpec) -> dict[str, Any]:
    """The :class:`~llmdr.results.RunConfig` loop settings of a method: the paper's with ``paper``, then its own."""
    return {**(PAPER_SETTINGS if spec.paper else {}), **dict(spec.settings)}


def check_loop_settings(spec: MethodSpec) -> None:
    """Raise :class:`BenchConfigError` for loop settings on a method without the loop, or a bad value."""
    where = f"method {spec.label!r}"
    if (spec.paper or spec.settings) and split_spec(spec.method)[0] != "llmdr":
        raise BenchConfigError(f"{where}: paper and {', '.join(LOOP_KEYS)} apply to llmdr methods only")
    for key, value in spec.settings:
        if key not in LOOP_KINDS:
            raise BenchConfigError(f"{where}: unknown loop setting {key!r}; known: {', '.join(LOOP_KEYS)}")
        kind = LOOP_KINDS[key]
        if not (isinstance(value, bool) if kind is bool else _is_number(value, whole=kind is int)):
            what = {bool: "true or false", int: "an integer", float: "a number"}[kind]
            raise BenchConfigError(f"{where}: {key} must be {what}, got {value!r}")
    try:
        RunConfig("llmdr", detection_window=1, plan_length=max(spec.plan_length or (1,)), **loop_settings(spec))
    except ValueError as exc:
        raise BenchConfigError(f"{where}: {exc}") from None


def _is_number(value: Any, whole: bool) -> bool:
    if isinstance(value, bool):
        return False
    return isinstance(value, int) or (not whole and isinstance(value, float))


def mode_tag(paper: bool, settings: tuple[tuple[str, Any], ...]) -> str:
    """``paper``, ``paper+early_replan``, ``resolve_steps=8``, ``no_escalate``: what a label adds (``""``: nothing)."""
    parts = ["paper"] if paper else []
    for key, value in settings:
        if isinstance(value, bool):
            parts.append(key if value else f"no_{key}")
        else:
            parts.append(f"{key}={value:g}" if isinstance(value, float) else f"{key}={value}")
    return "+".join(parts)


def parse_mode(text: str, where: str) -> tuple[bool, tuple[tuple[str, Any], ...]]:
    """``paper`` and the settings of a :func:`mode_tag` text (``BenchConfigError`` naming ``where``)."""
    paper, settings = False, {}
    for part in (p.strip() for p in text.split("+") if p.strip()):
        key, eq, value = part.partition("=")
        if part == "paper":
            paper = True
        elif eq:
            settings[key.strip()] = _number(value.strip(), where)
        else:
            settings[part.removeprefix("no_")] = not part.startswith("no_")
    return paper, tuple(sorted(settings.items()))


def _number(text: str, where: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        raise BenchConfigError(f"{where}: {text!r} is not a number") from None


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
    lacam = _LACAM_RE.match(text.strip())
    if lacam is not None:
        return lacam_method(lacam.group("paren") or lacam.group("colon") or "", text)
    m = _METHOD_RE.match(text.strip())
    if m is None:
        raise BenchConfigError(f"cannot read method {text!r}; expected e.g. base, base+shield, base+llmdr(rules), pibt")
    base, wrap, det = m.group("base").strip(), m.group("wrap"), m.group("det")
    if base in ("llmdr", "shield") and wrap is None:
        base, wrap = BASE, base
    if base in ("pibt", "lacam") and wrap is not None:
        raise BenchConfigError(f"method {text!r}: {base} runs without a policy, it takes no '+{wrap}'")
    if base == "pibt":
        return MethodSpec(label="pibt", method="pibt")
    policy = None if base == BASE else normalise_spec(base)
    det, _, mode = (det or "").partition(";")
    detector = normalise_spec(det) if det.strip() else "rules"
    paper, settings = parse_mode(mode, f"method {text!r}")
    label = tagged(_label(base, wrap, detector), mode_tag(paper, settings))
    return MethodSpec(label=label, method=wrap or "base", policy=policy, detector=detector, paper=paper, settings=settings)


def lacam_method(options: str, text: str) -> MethodSpec:
    """The ``lacam`` column with ``options`` (``time=2, refine=1``): method ``lacam:time=2,refine=1``,
    label ``lacam(time=2,refine=1)`` (``lacam`` without options)."""
    try:
        method = f"lacam:{format_options(check_method('lacam:' + options))}".removesuffix(":")
    except ValueError as exc:
        raise BenchConfigError(f"method {text!r}: {exc}") from None
    return MethodSpec(label=method_spec_label(method), method=method)


def _label(base: str, wrap: str | None, detector: str) -> str:
    if wrap is None:
        return base
    if wrap == "shield":
        return f"{base}+shield"
    kind, _, args = detector.partition(":")
    return f"{base}+llmdr({kind}: {args.replace(',', ', ')})" if args else f"{base}+llmdr({kind})"


def tagged(label: str, tag: str) -> str:
    """``base+llmdr(rules)`` with tag ``paper`` -> ``base+llmdr(rules; paper)`` (``label`` itself for no tag)."""
    if not tag:
        return label
    return f"{label[:-1]}; {tag})" if label.endswith(")") else f"{label}({tag})"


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
    changes |= _mode_changes(doc, base, where)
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
        label = method_spec_label(method) if method != "llmdr" else f"{BASE}+llmdr"
        changes.setdefault("label", tagged(label, mode_tag(changes.get("paper", False), changes.get("settings", ()))))
        return MethodSpec(**changes)
    return replace(base, **changes)


def _mode_changes(doc: dict[str, Any], base: MethodSpec | None, where: str) -> dict[str, Any]:
    """``paper``, ``settings`` and the label they imply, from a method mapping over its ``spec``'s."""
    if "paper" not in doc and not any(k in doc for k in LOOP_KEYS):
        return {}
    paper = doc.get("paper", base.paper if base else False)
    if not isinstance(paper, bool):
        raise BenchConfigError(f"{where}.paper must be true or false, got {paper!r}")
    settings = tuple(sorted({**dict(base.settings if base else ()), **{k: doc[k] for k in LOOP_KEYS if k in doc}}.items()))
    changes: dict[str, Any] = {"paper": paper, "settings": settings}
    if base is not None and "label" not in doc:
        changes["label"] = tagged(_untagged(base.label), mode_tag(paper, settings))
    return changes


def _untagged(label: str) -> str:
    """A label without its mode tag: ``base+llmdr(rules; paper)`` -> ``base+llmdr(rules)``."""
    head, sep, _ = label.rpartition("; ")
    return f"{head})" if sep and label.endswith(")") else label


def config_from_dict(doc: Any, default_name: str = "bench") -> BenchConfig:
    """A validated :class:`BenchConfig` from a parsed YAML/JSON document."""
    if not isinstance(doc, dict):
        raise BenchConfigError(f"a benchmark config is a mapping, got {type(doc).__name__}")
    unknown = set(doc) - CONFIG_KEYS
    if unknown:
        raise BenchConfigError(f"unknown key(s) {sorted(unknown)}; known: {sorted(CONFIG_KEYS)}")
    doc = expand_vars(doc)
    sets = doc.get("sets") or []
    if isinstance(sets, str | dict):
        sets = [sets]
    methods = doc.get("methods") or []
    if not isinstance(methods, list):
        raise BenchConfigError(f"'methods' must be a list, got {methods!r}")
    kwargs: dict[str, Any] = {
        "name": str(doc.get("name", default_name)),
        "sets": set_specs(sets),
        "methods": tuple(method_from_dict(m, f"methods[{i}]") for i, m in enumerate(methods)),
        "seeds": _int_tuple(doc.get("seeds", [0]), "seeds"),
        "limit": doc.get("limit"),
        "title": str(doc.get("title", "")),
        "layout": str(doc.get("layout", "map")),
        "semantics": str(doc.get("semantics", "dhc")),
    }
    if doc.get("policy") not in (None, "default"):
        kwargs["policy"] = normalise_spec(str(doc["policy"]))
    return _checked(BenchConfig(**kwargs))


def set_specs(entries: Any) -> tuple[str, ...]:
    """The set specs of a document's ``sets``: strings as given (a ``generate:`` string in its
    canonical form), each ``generate`` mapping as one canonical string per team size."""
    if not isinstance(entries, list):
        raise BenchConfigError(f"'sets' must be a list, got {entries!r}")
    out: list[str] = []
    for i, entry in enumerate(entries):
        if isinstance(entry, dict):
            out.extend(g.spec for g in generated_from_dict(entry, f"sets[{i}]"))
        elif is_generated(str(entry)):
            out.append(parse_generated(str(entry)).spec)
        else:
            out.append(str(entry))
    return tuple(out)


def _checked(config: BenchConfig) -> BenchConfig:
    """``config``, after checking that each label names one method."""
    runs: dict[str, tuple[Any, ...]] = {}
    for v in variants(config):
        key = (v.spec.method, v.spec.policy, v.spec.detector, v.spec.fallback, v.spec.max_steps, v.spec.paper,
               v.spec.settings)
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
