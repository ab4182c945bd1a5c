"""Tables from a results file alone, in the paper's layouts, as Markdown, CSV and LaTeX.

Layouts:

* ``map`` (Tables 1 and 2): a row per map x agents, a column triple (EL, SR, ISR) per
  method, and the set's mean makespan lower bound (LB) as a reference column.
* ``params`` (Table 3): a row per (DWL, EPL) point of each method entry, columns SR, ISR and EL.

EL is the mean episode length (a failed episode counts ``max_steps``), SR the share of
episodes solved, ISR (individual success rate, our addition to the paper's tables) the mean
share of agents on their goal at the end, both in percent; a percentage below 100 is never
printed as 100. Rows that hold an error are left out of the means and counted in the notes;
rows written before ISR was recorded print ``-``. Best values are bold: per row in ``map``
layout (highest SR and ISR, lowest EL, ties all bold, compared as printed), per set in
``params`` layout.

Each LLMDR column's loop is read from its rows' recorded configs: a note says which columns
ran the paper's loop and which extensions the others had on, and a column that ran the
paper's loop under a label that does not say so is shown as ``LABEL [paper]``.

Published numbers are quoted beside ours, marked as quoted, where the results hold rows they
compare with: POGEMA's CSR on its benchmark sets (:func:`quoted_markdown`), and the LLMDR paper's
Table 1 (:mod:`llmdr.bench.paper_tables`) on ``paper300/warehouse_*`` sets for the columns that run
one of its base models (policy ``primal``, ``dhc``, ``dcc``, ``sacha`` or ``eph``, alone or with
``+llmdr(...)``): :func:`paper_markdown`, and a second LaTeX table (:func:`paper_latex`).
"""

from __future__ import annotations

import csv
import io
import re
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llmdr.bench.paper_tables import TABLE1_ARCHS, TABLE1_SOURCE, paper_column, table1_cell
from llmdr.bench.plan import natural_key
from llmdr.bench.store import Results
from llmdr.bench.tasks import LLM_FIELDS
from llmdr.results import RunConfig
from llmdr.specs import split_spec

EL_DIGITS = 2


@dataclass(frozen=True)
class Cell:
    """One method on one set (or one parameter point).

    Attributes:
        n: episodes counted (those without an error).
        errors: episodes that raised.
        sr: success rate, percent.
        isr: mean individual success rate (share of agents on their goal at the end), percent.
        el: mean episode length.
        sum_of_costs: mean sum of costs.
        wall_time: mean seconds per episode.
    """

    n: int
    errors: int
    sr: float
    isr: float
    el: float
    sum_of_costs: float
    wall_time: float


@dataclass(frozen=True)
class Row:
    """One table row: a set, and for ``params`` layout a method entry's (DWL, EPL) point.

    Attributes:
        set: the set id; map, agents: its labels; lower_bound: mean makespan lower bound.
        cells: column label -> cell (``map`` layout) or the one point's cell under ``"point"``.
        section: the method entry (``params`` layout), dwl and epl: the point.
    """

    set: str
    map: str
    agents: int
    lower_bound: float | None
    cells: dict[str, Cell]
    section: str = ""
    dwl: int | None = None
    epl: int | None = None


@dataclass(frozen=True)
class Summary:
    """Everything a report prints: the table, the LLM totals and the notes."""

    title: str
    layout: str
    columns: tuple[str, ...]
    rows: tuple[Row, ...]
    llm_totals: dict[str, dict[str, float]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    display: dict[str, str] = field(default_factory=dict)
    policies: dict[str, str] = field(default_factory=dict)  # column label -> its rows' policy spec
    method_kinds: dict[str, str] = field(default_factory=dict)  # column label -> base, llmdr, pibt, ...

    def shown(self, label: str) -> str:
        """A column's printed name: its label, marked when another detector stood in."""
        return self.display.get(label, label)


def cell(rows: Sequence[dict[str, Any]]) -> Cell:
    """The means over episode rows (error rows counted apart)."""
    ok = [r for r in rows if not r.get("error")]
    n = len(ok)

    def mean(key: str) -> float:
        vals = [float(r[key]) for r in ok if r.get(key) is not None]
        return sum(vals) / len(vals) if vals else float("nan")

    sr = 100.0 * sum(bool(r["success"]) for r in ok) / n if n else float("nan")
    return Cell(n, len(rows) - n, sr, 100.0 * mean("isr"), mean("steps"), mean("sum_of_costs"), mean("wall_time"))


def lower_bound_mean(rows: Iterable[dict[str, Any]]) -> float | None:
    """Mean of the per-instance makespan lower bounds (each instance once)."""
    per_instance = {r["instance"]: r["lower_bound"] for r in rows if r.get("lower_bound") is not None}
    return sum(per_instance.values()) / len(per_instance) if per_instance else None


def _ordered(found: Iterable[str], preferred: Iterable[str], key: Any = None) -> list[str]:
    """``preferred`` entries that occur in ``found``, then the rest (sorted by ``key`` if given)."""
    found = list(dict.fromkeys(found))
    first = [x for x in dict.fromkeys(preferred) if x in found]
    rest = [x for x in found if x not in first]
    return first + (sorted(rest, key=key) if key else rest)


def set_order(results: Results) -> list[str]:
    """Set ids in the order of the runs' configs, then any others naturally sorted."""
    preferred = [s["id"] for h in results.headers for s in h.get("sets", [])]
    return _ordered((r["set"] for r in results.episodes), preferred, key=natural_key)


def column_order(results: Results) -> list[str]:
    """Column labels in the order of the runs' configs, then in order of appearance."""
    preferred = [v["label"] for h in results.headers for v in h.get("variants", [])]
    return _ordered((r["method"] for r in results.episodes), preferred)


def choose_layout(results: Results, layout: str = "auto") -> str:
    """``map`` or ``params``; ``auto`` takes the config's layout, else ``map``."""
    if layout != "auto":
        return layout
    return str(results.header.get("config", {}).get("layout", "map"))


def summarize(results: Results, layout: str = "auto", title: str | None = None) -> Summary:
    """The table, LLM totals and notes of a results file (see the module docstring)."""
    layout = choose_layout(results, layout)
    by_set: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in results.episodes:
        by_set[r["set"]].append(r)
    sets = set_order(results)
    columns = column_order(results)
    rows = _map_rows(by_set, sets, columns) if layout == "map" else _param_rows(results, by_set, sets)
    head_title = results.header.get("config", {}).get("title", "")
    return Summary(
        title if title is not None else head_title, layout, tuple(columns), tuple(rows),
        llm_totals(results.episodes, columns), tuple(notes(results, rows, columns)),
        display_labels(results.episodes), *column_methods(results.episodes),
    )


def column_methods(episodes: Sequence[dict[str, Any]]) -> tuple[dict[str, str], dict[str, str]]:
    """Per column label, its rows' policy spec (columns with a policy only) and method kind.

    Returns:
        ``(policies, method_kinds)``, e.g. ``({"dhc+llmdr(rules)": "dhc"}, {"dhc+llmdr(rules)": "llmdr"})``;
        the kind is read from the row's ``method_kind``, else from its recorded config's method.
    """
    policies: dict[str, str] = {}
    kinds: dict[str, str] = {}
    for r in episodes:
        if r.get("policy"):
            policies.setdefault(r["method"], str(r["policy"]))
        kind = r.get("method_kind") or split_spec(str((r.get("config") or {}).get("method", "")))[0]
        if kind:
            kinds.setdefault(r["method"], str(kind))
    return policies, kinds


def display_labels(episodes: Sequence[dict[str, Any]]) -> dict[str, str]:
    """``LABEL [paper]`` for a column that ran the paper's loop under a label without ``paper``, then
    ``[stand-in: DETECTOR]`` for a column that ran with a fall-back detector."""
    out: dict[str, str] = {}
    for r in episodes:
        if loop_text(r) == PAPER_LOOP and "paper" not in r["method"]:
            out.setdefault(r["method"], f"{r['method']} [paper]")
    for r in episodes:
        if r.get("detector_note"):
            out[r["method"]] = f"{out.get(r['method'], r['method'])} [stand-in: {r['detector']}]"
    return out


PAPER_LOOP = "the paper's loop"


def loop_text(row: dict[str, Any]) -> str | None:
    """What an LLMDR row's loop was: :data:`PAPER_LOOP`, or the extensions it had on with their values.

    Returns:
        ``None`` for other methods, and for rows whose config cannot be read as a
        :class:`~llmdr.results.RunConfig` (e.g. written before the extensions were recorded).
    """
    try:
        cfg = RunConfig(**row["config"])
    except (KeyError, TypeError, ValueError):
        return None
    if cfg.method != "llmdr":
        return None
    values = {"resolve_steps": f"resolve_steps={cfg.resolve_steps}", "block_cost": f"block_cost={cfg.block_cost:g}",
              "escalate": f"escalate (memory {cfg.memory})"}
    return "extensions " + ", ".join(values.get(e, e) for e in cfg.extensions) if cfg.extensions else PAPER_LOOP


def loop_notes(episodes: Sequence[dict[str, Any]], columns: Sequence[str]) -> list[str]:
    """One note per distinct loop: ``the paper's loop: A, B.``, ``extensions early_replan, ...: C.``"""
    per_loop: dict[str, list[str]] = defaultdict(list)
    seen: set[tuple[str, str]] = set()
    for r in sorted(episodes, key=lambda r: columns.index(r["method"]) if r["method"] in columns else len(columns)):
        text = loop_text(r)
        if text is not None and (text, r["method"]) not in seen:
            seen.add((text, r["method"]))
            per_loop[text].append(r["method"])
    return [f"{text}: {', '.join(labels)}." for text, labels in per_loop.items()]


def _map_rows(by_set: dict[str, list[dict[str, Any]]], sets: list[str], columns: list[str]) -> list[Row]:
    out = []
    for s in sets:
        rows = by_set[s]
        per_col: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for r in rows:
            per_col[r["method"]].append(r)
        cells = {c: cell(per_col[c]) for c in columns if per_col.get(c)}
        out.append(Row(s, rows[0]["map"], int(rows[0]["agents"]), lower_bound_mean(rows), cells))
    return out


def _sections(results: Results) -> list[tuple[str, list[tuple[int, int]]]]:
    """(method label, its (DWL, EPL) points) per method entry of the latest config, else per
    method label in the rows."""
    methods = results.header.get("config", {}).get("methods", [])
    if methods:
        return [(m["label"], [(d, e) for d in m["detection_window"] for e in m["plan_length"]]) for m in methods]
    points: dict[str, list[tuple[int, int]]] = defaultdict(list)
    for r in results.episodes:
        p = (int(r["dwl"]), int(r["epl"]))
        if p not in points[r["method_label"]]:
            points[r["method_label"]].append(p)
    return [(k, sorted(v)) for k, v in points.items()]


def _param_rows(results: Results, by_set: dict[str, list[dict[str, Any]]], sets: list[str]) -> list[Row]:
    out = []
    sections = _sections(results)
    for s in sets:
        rows = by_set[s]
        lb = lower_bound_mean(rows)
        for i, (label, points) in enumerate(sections):
            for dwl, epl in points:
                match = [r for r in rows if r["method_label"] == label and r["dwl"] == dwl and r["epl"] == epl]
                if match:
                    out.append(Row(s, rows[0]["map"], int(rows[0]["agents"]), lb, {"point": cell(match)},
                                   f"{i}:{label}", dwl, epl))
    return out


def llm_totals(episodes: Sequence[dict[str, Any]], columns: Sequence[str]) -> dict[str, dict[str, float]]:
    """Per column: episodes and the sums of LLM calls, tokens, cost, cache hits, retries, fall-backs."""
    out: dict[str, dict[str, float]] = {c: {"episodes": 0, **{k: 0 for k in (*LLM_FIELDS, "tokens")}} for c in columns}
    for r in episodes:
        t = out.setdefault(r["method"], {"episodes": 0, **{k: 0 for k in (*LLM_FIELDS, "tokens")}})
        t["episodes"] += 1
        for k in (*LLM_FIELDS, "tokens"):
            t[k] += r.get(k) or 0
    return out


def solver_notes(episodes: Sequence[dict[str, Any]]) -> list[str]:
    """Per search column (rows with a ``lacam`` outcome), how many episodes it found unsolvable
    (search space exhausted) and how many ran out of budget: ``lacam: 2 unsolvable, 1 timeout of 100.``"""
    counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for r in episodes:
        if isinstance(r.get("lacam"), dict):
            counts[r["method"]][str(r["lacam"].get("status"))] += 1
    out = []
    for label, c in counts.items():
        parts = [f"{c[s]} {s}" for s in ("unsolvable", "timeout") if c[s]]
        if parts:
            out.append(f"{label}: {', '.join(parts)} of {sum(c.values())} (unsolvable: search space exhausted, "
                       "no solution exists; timeout: the budget ran out).")
    return out


def _policy_text(row: dict[str, Any]) -> str:
    """A row's policy: its spec, with the name it ran under when that says more (e.g. ``dcc (DCC
    architecture, weights trained by llmdr's imitation learning)``)."""
    spec, name = str(row["policy"]), row.get("policy_name")
    return f"{spec} ({name})" if name and name != spec and not spec.startswith(str(name)) else spec


def mixed_notes(episodes: Sequence[dict[str, Any]], field: str, what: str) -> list[str]:
    """One warning per column whose episodes hold more than one value of ``field`` (``what`` names those
    values): a results file resumed after the model or the code changed, before every episode ran again."""
    seen: dict[str, dict[str, int]] = defaultdict(dict)
    for r in episodes:
        if r.get(field):
            counts = seen[r["method"]]
            counts[r[field]] = counts.get(r[field], 0) + 1
    return [f"{label}: its episodes ran with {len(c)} different {what} "
            f"({', '.join(f'{n} with {w}' for w, n in c.items())}); run the bench again to bring them all to the current one."
            for label, c in seen.items() if len(c) > 1]


def notes(results: Results, rows: Sequence[Row], columns: Sequence[str]) -> list[str]:
    """Detector stand-ins, errors and incomplete cells, one sentence each."""
    out = []
    stand_ins: dict[str, str] = {}
    for r in results.episodes:
        if r.get("detector_note"):
            stand_ins.setdefault(r["method"], r["detector_note"])
    out += [f"{label}: {note}." for label, note in stand_ins.items()]
    policies = sorted({_policy_text(r) for r in results.episodes if r.get("policy") and r["method"].startswith("base")})
    if policies:
        out.append(f"base is the policy {', '.join(policies)}.")
    out += loop_notes(results.episodes, columns)
    out += solver_notes(results.episodes)
    out += mixed_notes(results.episodes, "policy_weights", "weights files of the policy")
    out += mixed_notes(results.episodes, "code", "versions of llmdr's code")
    errors: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in results.episodes:
        if r.get("error"):
            errors[r["method"]].append(r)
    for label, errs in errors.items():
        first = errs[0]
        out.append(f"{label}: {len(errs)} episode(s) raised and are left out, e.g. {first['set']} #{first['instance']}: "
                   f"{first['error']}")
    sizes = {s["id"]: s["size"] * len(h.get("config", {}).get("seeds", [0]))
             for h in results.headers[-1:] for s in h.get("sets", [])}
    for row in rows:
        for label, c in row.cells.items():
            want = sizes.get(row.set)
            if want is not None and c.n + c.errors < want:
                name = label if label != "point" else f"{row.section.split(':', 1)[1]} DWL={row.dwl} EPL={row.epl}"
                out.append(f"{name} on {row.set}: {c.n + c.errors} of {want} episodes (run incomplete).")
    return out


# -- formatting -----------------------------------------------------------------------------
def fmt_el(v: float) -> str:
    return "-" if v != v else f"{v:.{EL_DIGITS}f}"


def fmt_sr(v: float) -> str:
    """A percentage (SR or ISR) with one decimal, ``.0`` dropped; below 100 never shown as 100."""
    if v != v:
        return "-"
    text = f"{v:.1f}" if v >= 100 or f"{v:.1f}" != "100.0" else "99.9"
    return (text[:-2] if text.endswith(".0") else text) + "%"


def _best(values: Sequence[str], higher: bool) -> set[int]:
    """Indices of the best printed values (ties included)."""
    nums = [(i, float(v.rstrip("%"))) for i, v in enumerate(values) if v != "-"]
    if not nums:
        return set()
    target = max(x for _, x in nums) if higher else min(x for _, x in nums)
    return {i for i, x in nums if x == target}


MAP_METRICS = ("EL", "SR", "ISR")  # the columns per method in ``map`` layout


def map_table(summary: Summary) -> tuple[list[str], list[list[str]], list[list[bool]]]:
    """Header, cells and bold flags of the ``map`` layout (flat columns ``LABEL EL``, ``LABEL SR``,
    ``LABEL ISR``)."""
    header = ["Map", "Agents", "LB"] + [f"{summary.shown(c)} {m}" for c in summary.columns for m in MAP_METRICS]
    body, bold = [], []
    for row in summary.rows:
        els = [fmt_el(row.cells[c].el) if c in row.cells else "-" for c in summary.columns]
        srs = [fmt_sr(row.cells[c].sr) if c in row.cells else "-" for c in summary.columns]
        isrs = [fmt_sr(row.cells[c].isr) if c in row.cells else "-" for c in summary.columns]
        best = (_best(els, higher=False), _best(srs, higher=True), _best(isrs, higher=True))
        lb = fmt_el(row.lower_bound) if row.lower_bound is not None else "-"
        body.append([row.map, str(row.agents), lb] + [x for triple in zip(els, srs, isrs, strict=True) for x in triple])
        bold.append([False, False, False] + [i in b for i in range(len(summary.columns)) for b in best])
    return header, body, bold


def params_table(summary: Summary) -> tuple[list[str], list[list[str]], list[list[bool]]]:
    """Header, cells and bold flags of the ``params`` layout (best per set)."""
    header = ["Map", "Agents", "Method", "DWL", "EPL", "SR (%)", "ISR (%)", "EL"]
    body = []
    for row in summary.rows:
        c = row.cells["point"]
        body.append([row.map, str(row.agents), row.section.split(":", 1)[1], str(row.dwl), str(row.epl),
                     fmt_sr(c.sr).rstrip("%"), fmt_sr(c.isr).rstrip("%"), fmt_el(c.el)])
    bold = [[False] * len(header) for _ in body]
    for s in dict.fromkeys(r.set for r in summary.rows):
        idx = [i for i, r in enumerate(summary.rows) if r.set == s]
        for col, higher in ((5, True), (6, True), (7, False)):
            for j in _best([body[i][col] for i in idx], higher):
                bold[idx[j]][col] = True
    return header, body, bold


def table(summary: Summary) -> tuple[list[str], list[list[str]], list[list[bool]]]:
    """The summary's table in its layout."""
    return map_table(summary) if summary.layout == "map" else params_table(summary)


def to_markdown(summary: Summary, totals: bool = True) -> str:
    """The table (best in bold), the notes and, with ``totals``, the LLM totals, as Markdown."""
    header, body, bold = table(summary)
    lines = [f"**{summary.title}**", ""] if summary.title else []
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join("---" if i < 2 else "---:" for i in range(len(header))) + "|")
    for cells, flags in zip(body, bold, strict=True):
        lines.append("| " + " | ".join(f"**{c}**" if f else c for c, f in zip(cells, flags, strict=True)) + " |")
    if summary.notes:
        lines += [""] + [f"- {n}" for n in summary.notes]
    llm_table = llm_totals_markdown(summary) if totals else ""
    if llm_table:
        lines += ["", llm_table]
    for quoted in (quoted_markdown(summary), paper_markdown(summary)):
        if quoted:
            lines += ["", quoted]
    return "\n".join(lines) + "\n"


POGEMA_SET = re.compile(r"pogema_(?P<kind>[a-z]+)_(?P<agents>\d+)agents")


def quoted_markdown(summary: Summary) -> str:
    """Published CSR of other methods on the POGEMA benchmark sets in the report, marked as quoted
    (from :data:`llmdr.integrations.pogema.PUBLISHED_CSR`); ``""`` when no row is such a set."""
    from llmdr.integrations.pogema import PUBLISHED_CSR, PUBLISHED_SOURCE  # data only: no pogema import

    lines: list[str] = []
    for row in summary.rows:
        m = POGEMA_SET.search(row.set)
        published = PUBLISHED_CSR.get(m.group("kind"), {}) if m else {}
        for name, by_agents in published.items():
            if m and int(m.group("agents")) in by_agents:
                lines.append(f"| {row.map} | {row.agents} | {name} (quoted) | {by_agents[int(m.group('agents'))]:.2f} |")
    if not lines:
        return ""
    head = ["| Map | Agents | Method | CSR |", "|---|---:|---|---:|"]
    note = (f"Published CSR, quoted (not run here): {PUBLISHED_SOURCE}; measured under the benchmark's protocol "
            "(on_target nothing, soft collisions: llmdr's dhc rules, as the pogema config runs), not under "
            "semantics pogema.")
    return "\n".join([note, "", *head, *lines])



# -- the paper's Table 1 beside ours --------------------------------------------------------
PAPER300_WAREHOUSE = re.compile(r"(?:^|/)paper300/warehouse_(?P<agents>\d+)agents$")


@dataclass(frozen=True)
class ArchColumn:
    """One of our columns that runs one of the paper's base models, and the paper column it meets.

    Attributes:
        label: our column's label, e.g. ``dhc+llmdr(rules)``.
        arch: the policy kind, a key of :data:`~llmdr.bench.paper_tables.TABLE1_ARCHS`.
        policy: the column's policy spec, e.g. ``dhc`` or ``dhc:PATH/TO/dhc.pth``.
        paper: the paper's column name, e.g. ``DHC+LLMDR``; ``EPH`` / ``EPH+LLMDR`` for EPH with
            its inference tricks on, which Table 1 does not have.
    """

    label: str
    arch: str
    policy: str
    paper: str


def _eph_tricks_on(arg: str) -> bool:
    """An ``eph`` spec argument turns on one of EPH's inference tricks (or its ensemble)."""
    options = [part.partition("=") for part in arg.split(",") if "=" in part]
    return any(key.strip() != "selective" and value.strip() not in ("0", "") for key, _, value in options)


def arch_column(label: str, policy: str, kind: str) -> ArchColumn | None:
    """The :class:`ArchColumn` of a column, ``None`` unless it runs a paper base model alone or with LLMDR."""
    arch, arg = split_spec(policy)
    if arch not in TABLE1_ARCHS or kind not in ("base", "llmdr"):
        return None
    paper = paper_column(arch, kind == "llmdr")
    if arch == "eph" and _eph_tricks_on(arg):
        paper = paper.replace("EPH*", "EPH", 1)
    return ArchColumn(label, arch, policy, paper)


def arch_columns(summary: Summary) -> list[ArchColumn]:
    """The summary's columns that run one of the paper's base models, in the paper's order of
    architectures (PRIMAL, DHC, DCC, SACHA, EPH), each architecture's columns in report order."""
    found = [arch_column(c, summary.policies.get(c, ""), summary.method_kinds.get(c, "")) for c in summary.columns]
    cols = [c for c in found if c is not None]
    order = list(TABLE1_ARCHS)
    return sorted(cols, key=lambda c: order.index(c.arch))  # stable: report order within an architecture


def weights_text(policy: str) -> str:
    """Whose weights a base-model policy spec ran: ``dhc`` -> llmdr's own, ``dhc:PATH`` -> the file's."""
    arch, arg = split_spec(policy)
    first = arg.partition(",")[0].strip()
    if not first or "=" in first:
        return (f"{policy}: the {TABLE1_ARCHS[arch].rstrip('*')} architecture, weights trained by llmdr's imitation "
                "learning (llmdr's weights, not the authors')")
    return f"{policy}: the {TABLE1_ARCHS[arch].rstrip('*')} architecture with the weights in {first}"


def paper_table(summary: Summary) -> tuple[list[str], list[list[str]], list[ArchColumn]]:
    """Header and cells of our paper300 warehouse rows beside the paper's Table 1: per architecture
    column, our EL and SR then the paper's (``NAME (paper) EL``, ``NAME (paper) SR``); a paper cell
    the paper does not have is ``""``. Empty lists when no row is a paper300 warehouse set run by
    one of the paper's base models."""
    rows = sorted((r for r in summary.rows if PAPER300_WAREHOUSE.search(r.set)), key=lambda r: r.agents)
    cols = [c for c in arch_columns(summary) if any(c.label in r.cells for r in rows)]
    if not cols:
        return [], [], []
    header = ["Map", "Agents"]
    for c in cols:
        header += [f"{summary.shown(c.label)} EL", f"{summary.shown(c.label)} SR", f"{c.paper} (paper) EL",
                   f"{c.paper} (paper) SR"]
    body = []
    for row in rows:
        cells = [row.map, str(row.agents)]
        for c in cols:
            ours, quoted = row.cells.get(c.label), table1_cell(c.paper, row.agents)
            cells += [fmt_el(ours.el), fmt_sr(ours.sr)] if ours else ["-", "-"]
            cells += [f"{quoted.el:.2f}", f"{quoted.sr:g}%"] if quoted else ["", ""]
        body.append(cells)
    return header, body, cols


def paper_note(body: Sequence[Sequence[str]], cols: Sequence[ArchColumn]) -> str:
    """The sentence under the side-by-side table: what is quoted, from where, and whose weights are ours."""
    policies = "; ".join(dict.fromkeys(weights_text(c.policy) for c in cols))
    note = (f"Columns marked (paper) are quoted, not run here: {TABLE1_SOURCE}, with the authors' own weights, "
            "and a language model as the detector in its +LLMDR columns (the paper tests gpt-3.5-turbo and gpt-4o; "
            f"Table 1 does not say which). Ours ran here, each +LLMDR column with the detector its label names: "
            f"{policies}.")
    if any(cell == "" for row in body for cell in row):
        note += " An empty cell is one the paper does not have (it has no PRIMAL+LLMDR, no SACHA+LLMDR column)."
    return note


def paper_markdown(summary: Summary) -> str:
    """Our paper300 warehouse rows of the paper's base models beside the paper's Table 1, marked as
    quoted (see :func:`paper_table`); ``""`` when the results hold no such rows."""
    header, body, cols = paper_table(summary)
    if not body:
        return ""
    lines = ["**Beside the LLMDR paper's Table 1 (paper cells quoted)**", "", paper_note(body, cols), "",
             "| " + " | ".join(header) + " |", "|---|---|" + "---:|" * (len(header) - 2)]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return "\n".join(lines)

def llm_totals_markdown(summary: Summary) -> str:
    """Per-method totals of LLM calls, tokens and cost, as a Markdown table; only the methods that
    used an LLM (a call, a cache hit or a fallback), and ``""`` when none did."""
    cols = ["episodes", "llm_calls", "prompt_tokens", "completion_tokens", "cost_usd", "cache_hits", "retries", "fallbacks"]
    used = {label: t for label, t in summary.llm_totals.items()
            if any(t.get(k, 0) for k in ("llm_calls", "cache_hits", "fallbacks", "breaker_open"))}
    if not used:
        return ""
    lines = ["| Method | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for label, t in used.items():
        vals = [f"{t[c]:.4f}" if c == "cost_usd" else f"{int(t[c])}" for c in cols]
        lines.append(f"| {label} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def to_csv(summary: Summary) -> str:
    """The table as CSV (no bold; numbers as printed, SR without the % sign)."""
    header, body, _ = table(summary)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([[c.rstrip("%") for c in row] for row in body])
    return buf.getvalue()


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
        "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def tex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    return "".join(_TEX.get(ch, ch) for ch in text)


def _tex_bold(text: str) -> str:
    return r"\textbf{" + text + "}"


def to_latex(summary: Summary) -> str:
    """The table as a LaTeX ``table`` (needs ``booktabs`` and ``multirow``), as in the paper."""
    header, body, bold = table(summary)
    cells = [[_tex_bold(tex_escape(c)) if f else tex_escape(c) for c, f in zip(row, fl, strict=True)]
             for row, fl in zip(body, bold, strict=True)]
    lines = ["% requires \\usepackage{booktabs,multirow}", r"\begin{table}[htbp]", r"\centering"]
    if summary.title:
        lines.append(r"\caption{" + tex_escape(summary.title) + "}")
    if summary.layout == "map":
        lines += _latex_map(summary, body, cells)
    else:
        lines += [r"\begin{tabular}{@{}" + "c" * len(header) + "@{}}", r"\toprule",
                  " & ".join(tex_escape(h) for h in header) + r" \\", r"\midrule"]
        lines += [" & ".join(row) + r" \\" for row in cells]
        lines += [r"\bottomrule", r"\end{tabular}"]
    lines.append(r"\end{table}")
    return "\n".join(lines + paper_latex(summary)) + "\n"


def paper_latex(summary: Summary) -> list[str]:
    """:func:`paper_markdown`'s table as a second LaTeX ``table`` (its note as the caption); ``[]``
    when the results hold no paper300 warehouse rows of the paper's base models."""
    _, body, cols = paper_table(summary)
    if not body:
        return []
    names = [n for c in cols for n in (summary.shown(c.label), f"{c.paper} (paper)")]
    out = [r"\begin{table}[htbp]", r"\centering", r"\caption{" + tex_escape(paper_note(body, cols)) + "}",
           r"\begin{tabular}{@{}cc" + "cc" * len(names) + "@{}}", r"\toprule"]
    out.append(r"\multirow{2}{*}{Map} & \multirow{2}{*}{Agents} & "
               + " & ".join(r"\multicolumn{2}{c}{" + tex_escape(n) + "}" for n in names) + r" \\")
    out.append(" ".join(f"\\cmidrule(lr){{{3 + 2 * i}-{4 + 2 * i}}}" for i in range(len(names))))
    out.append(" & & " + " & ".join(["EL & SR"] * len(names)) + r" \\")
    out.append(r"\midrule")
    out += [" & ".join(tex_escape(c) for c in row) + r" \\" for row in body]
    out += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return out


def _latex_map(summary: Summary, body: list[list[str]], cells: list[list[str]]) -> list[str]:
    n, k = len(summary.columns), len(MAP_METRICS)
    out = [r"\begin{tabular}{@{}ccc" + "c" * k * n + "@{}}", r"\toprule"]
    out.append(r"\multirow{2}{*}{Map} & \multirow{2}{*}{Agents} & \multirow{2}{*}{LB} & "
               + " & ".join(f"\\multicolumn{{{k}}}{{c}}{{" + tex_escape(summary.shown(c)) + "}" for c in summary.columns)
               + r" \\")
    out.append(" ".join(f"\\cmidrule(lr){{{4 + k * i}-{3 + k * (i + 1)}}}" for i in range(n)))
    out.append(" & & & " + " & ".join([" & ".join(MAP_METRICS)] * n) + r" \\")
    maps = [row[0] for row in body]
    for i, row in enumerate(cells):
        first = i == 0 or maps[i] != maps[i - 1]
        if first:
            out.append(r"\midrule")
            span = _run_length(maps, i)
            row = [f"\\multirow{{{span}}}{{*}}{{\\texttt{{{row[0]}}}}}"] + row[1:]
        else:
            row = [""] + row[1:]
        out.append(" & ".join(row) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    return out


def _run_length(items: Sequence[str], start: int) -> int:
    """How many items from ``start`` on equal ``items[start]`` in a row."""
    n = start
    while n < len(items) and items[n] == items[start]:
        n += 1
    return n - start


def write_tables(summary: Summary, out_dir: str | Path, stem: str = "results") -> list[Path]:
    """Write ``STEM.md`` (table, notes, LLM totals), ``STEM.csv`` and ``STEM.tex``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext, text in (("md", to_markdown(summary)), ("csv", to_csv(summary)), ("tex", to_latex(summary))):
        p = out / f"{stem}.{ext}"
        p.write_text(text)
        paths.append(p)
    return paths
