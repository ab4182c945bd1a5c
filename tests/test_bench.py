"""Benchmark configs, detector fall-back, the results store and the report, without running a pool."""

from __future__ import annotations

import csv
import io
import json
import socket
from pathlib import Path

import pytest

from bench_helpers import tiny_sets
from llmdr import RunConfig
from llmdr.bench import (
    BenchConfigError,
    MalformedRowWarning,
    config_from_dict,
    config_from_flags,
    load_bench_config,
    make_plan,
    parse_method,
    read_results,
    resolve_detectors,
    run_bench,
    shipped_configs,
    split_methods,
    summarize,
    to_csv,
    to_latex,
    to_markdown,
    variants,
)
from llmdr.bench.config import expand_vars
from llmdr.bench.preflight import detector_problem
from llmdr.bench.store import ResultsWriter, iter_rows, repair


# -- configs ---------------------------------------------------------------------------------
def test_parse_method_strings() -> None:
    m = parse_method("base")
    assert (m.label, m.method, m.policy) == ("base", "base", None)
    m = parse_method("base+llmdr(llm: model=gpt-4o, prompt=paper, gate=rules)")
    assert m.method == "llmdr" and m.detector == "llm:model=gpt-4o,prompt=paper,gate=rules"
    assert m.label == "base+llmdr(llm: model=gpt-4o, prompt=paper, gate=rules)"
    m = parse_method("greedy:noise=0.1+shield")
    assert (m.method, m.policy, m.label) == ("shield", "greedy:noise=0.1", "greedy:noise=0.1+shield")
    assert parse_method("llmdr").label == "base+llmdr(rules)"
    assert parse_method("pibt").method == "pibt"
    with pytest.raises(BenchConfigError, match="pibt runs without a policy"):
        parse_method("pibt+llmdr")


def test_split_methods_keeps_commas_inside_parentheses() -> None:
    assert split_methods("base, base+llmdr(llm: model=a, prompt=b),pibt") == [
        "base", "base+llmdr(llm: model=a, prompt=b)", "pibt",
    ]


def test_config_validation_names_the_bad_key() -> None:
    with pytest.raises(BenchConfigError, match="unknown key"):
        config_from_dict({"sets": ["a"], "methods": ["base"], "method": "x"})
    with pytest.raises(BenchConfigError, match=r"methods\[0\]: unknown key"):
        config_from_dict({"sets": ["a"], "methods": [{"spec": "base+llmdr", "dwl": [2]}]})
    with pytest.raises(BenchConfigError, match="plan_length 2 < detection_window 4"):
        config_from_dict({"sets": ["a"], "methods": [{"spec": "base+llmdr", "plan_length": [2]}]})
    with pytest.raises(BenchConfigError, match="'sets' is empty"):
        config_from_dict({"methods": ["base"]})


def test_shipped_configs_load_and_table3_has_five_points_and_the_paper() -> None:
    assert {"table1", "table2", "table3", "extensions"} <= set(shipped_configs())
    for name in ("table1", "table2", "table3", "extensions"):
        assert load_bench_config(name).name == name
    labels = [v.label for v in variants(load_bench_config("table3"))]
    assert labels == [
        "base+llmdr(rules) DWL=2 EPL=16", "base+llmdr(rules) DWL=4 EPL=16", "base+llmdr(rules) DWL=8 EPL=16",
        "base+llmdr(rules) DWL=4 EPL=8", "base+llmdr(rules) DWL=4 EPL=32", "base+llmdr(rules; paper)",
    ]
    assert variants(load_bench_config("table3"))[-1].run_config("learned", 0).is_paper
    assert "base+llmdr(rules; paper)" in [v.label for v in variants(load_bench_config("table2"))]


def test_the_extensions_config_adds_one_extension_at_a_time() -> None:
    cfg = load_bench_config("extensions")
    assert cfg.sets == ("paper100/warehouse_64agents",)
    on = [v.run_config(cfg.policy, 0).extensions for v in variants(cfg)]
    assert on == [(), ("early_replan",), ("resolve_steps",), ("block_cost",), ("escalate",), ("escalate", "complete"),
                  ("pace",), ("early_replan", "resolve_steps", "block_cost", "escalate", "complete", "pace")]


def test_paper_true_starts_from_the_papers_loop_and_keys_override() -> None:
    cfg = config_from_dict({"sets": ["x"], "methods": [
        {"spec": "base+llmdr(rules)", "paper": True},
        {"spec": "base+llmdr(rules)", "paper": True, "early_replan": True, "resolve_steps": 8},
        {"spec": "base+llmdr(rules)", "block_cost": 2.5},
    ]})
    paper, one, own = variants(cfg)
    assert paper.run_config("greedy", 3) == RunConfig.paper(policy="greedy", seed=3)
    assert paper.label == "base+llmdr(rules; paper)"
    rc = one.run_config("greedy", 0)
    assert (rc.early_replan, rc.resolve_steps, rc.block_cost, rc.escalate) == (True, 8, 0.0, False)
    assert one.label == "base+llmdr(rules; paper+early_replan+resolve_steps=8)"
    assert own.run_config("greedy", 0) == RunConfig(policy="greedy", block_cost=2.5)
    assert own.label == "base+llmdr(rules; block_cost=2.5)"
    again = parse_method(one.label)  # a label is a method string for the same column
    assert (again.paper, again.settings, again.label) == (True, one.spec.settings, one.label)


@pytest.mark.parametrize(("method", "message"), [
    ({"spec": "base", "paper": True}, "apply to llmdr methods only"),
    ({"spec": "base+llmdr", "paper": "yes"}, r"methods\[0\]\.paper must be true or false, got 'yes'"),
    ({"spec": "base+llmdr", "escalate": 1}, "escalate must be true or false, got 1"),
    ({"spec": "base+llmdr", "resolve_steps": 2.5}, "resolve_steps must be an integer, got 2.5"),
    ({"spec": "base+llmdr", "resolve_steps": 0}, "resolve_steps must be >= 1"),
    ("base+llmdr(rules; papr)", "unknown loop setting 'papr'"),
])
def test_loop_settings_are_checked(method: object, message: str) -> None:
    with pytest.raises(BenchConfigError, match=message):
        config_from_dict({"sets": ["x"], "methods": [method]})


def test_expand_vars_with_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LLMDR_TEST_X", "abc")
    monkeypatch.delenv("LLMDR_TEST_Y", raising=False)
    assert expand_vars({"a": ["${LLMDR_TEST_X}", "${LLMDR_TEST_Y:-dflt}"]}) == {"a": ["abc", "dflt"]}


# -- detector fall-back ------------------------------------------------------------------------
def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_fallback_to_rules_is_recorded() -> None:
    port = _closed_port()
    cfg = config_from_dict({
        "sets": ["x"],
        "methods": [{"spec": "base+llmdr(nosuch: a=1)", "label": "llm",
                     "fallback": [f"llm: model=m, base_url=http://127.0.0.1:{port}/v1", "rules"]}],
    })
    resolved, choices = resolve_detectors(cfg)
    assert resolved.methods[0].detector == "rules"
    note = choices["llm"].note
    assert "nosuch:a=1 unavailable" in note and "using rules" in note and f"127.0.0.1:{port}" in note


def test_no_usable_detector_is_an_error() -> None:
    cfg = config_from_flags(["x"], "base+llmdr(nosuch)")
    with pytest.raises(ValueError, match="no usable detector"):
        resolve_detectors(cfg)


def test_endpoint_problem() -> None:
    assert detector_problem("rules") is None
    assert "no server" in (detector_problem(f"llm:base_url=http://127.0.0.1:{_closed_port()}/v1") or "")


# -- the store ---------------------------------------------------------------------------------
def _episode(key: str, **fields: object) -> dict[str, object]:
    """An episode row with the identity fields a results file needs."""
    return {"kind": "episode", "key": key, "set": "s", "method": "base", "instance": 0, "success": True,
            "steps": 5, **fields}


def test_repair_cuts_a_torn_last_line(tmp_path: Path) -> None:
    p = tmp_path / "r.jsonl"
    with ResultsWriter(p) as w:
        w.append(_episode("a", v=1))
    with p.open("a") as fh:
        fh.write('{"kind": "episode", "key": "b", "v"')
    with pytest.warns(MalformedRowWarning, match=r"r\.jsonl:2: the last line is cut off"):
        assert [r["key"] for r in iter_rows(p)] == ["a"]
    assert repair(p) > 0
    with ResultsWriter(p) as w:
        w.append(_episode("c"))
    assert [json.loads(x)["key"] for x in p.read_text().splitlines()] == ["a", "c"]


# -- the report --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("bench")
    sets = [str(p) for p in tiny_sets(folder)]
    cfg = config_from_flags(sets, "base,base+llmdr(rules),pibt", policy="greedy:noise=0.3")
    out = folder / "results.jsonl"
    run_bench(cfg, out, workers=1)
    return out


def test_report_numbers_are_the_means_of_the_rows(tiny_results: Path) -> None:
    rows = [json.loads(x) for x in tiny_results.read_text().splitlines()]
    episodes = [r for r in rows if r["kind"] == "episode"]
    assert len(episodes) == 2 * 3 * 3
    summary = summarize(read_results(tiny_results))
    assert summary.columns == ("base", "base+llmdr(rules)", "pibt")
    assert [(r.map, r.agents) for r in summary.rows] == [("tiny", 3), ("tiny", 6)]
    for row in summary.rows:
        mine = [r for r in episodes if r["set"] == row.set]
        assert row.lower_bound == pytest.approx(sum(r["lower_bound"] for r in mine if r["method"] == "base") / 3)
        for label, c in row.cells.items():
            sel = [r for r in mine if r["method"] == label]
            assert c.n == 3 and c.errors == 0
            assert c.el == pytest.approx(sum(r["steps"] for r in sel) / 3)
            assert c.sr == pytest.approx(100 * sum(r["success"] for r in sel) / 3)
    table = list(csv.reader(io.StringIO(to_csv(summary))))
    assert table[0][:6] == ["Map", "Agents", "LB", "base EL", "base SR", "base ISR"]
    first = summary.rows[0].cells["base+llmdr(rules)"]
    assert float(table[1][6]) == pytest.approx(first.el, abs=0.005)
    assert float(table[1][7]) == pytest.approx(first.sr, abs=0.05)
    assert float(table[1][8]) == pytest.approx(first.isr, abs=0.05)


def test_llm_totals_list_only_methods_that_used_an_llm(tiny_results: Path) -> None:
    summary = summarize(read_results(tiny_results))
    label = next(iter(summary.llm_totals))
    summary.llm_totals[label]["llm_calls"] = 7
    lines = to_markdown(summary).splitlines()
    start = lines.index(next(line for line in lines if line.startswith("| Method | episodes | llm_calls")))
    assert lines[start + 2].startswith(f"| {label} | ") and "| 7 |" in lines[start + 2]
    assert start + 3 == len(lines)  # one row: the other methods used no LLM


def test_markdown_bolds_the_best_and_latex_is_paper_shaped(tiny_results: Path) -> None:
    summary = summarize(read_results(tiny_results))
    md = to_markdown(summary)
    best_sr = max(c.sr for c in summary.rows[1].cells.values())
    line = md.splitlines()[2 + 1]  # header, rule, first row, second row
    assert f"**{best_sr:.0f}%**" in line or f"**{best_sr:.1f}%**" in line
    assert "| Method | episodes | llm_calls" not in md  # no method used an LLM: no totals table
    tex = to_latex(summary)
    assert r"\multicolumn{3}{c}{base+llmdr(rules)}" in tex and r"\multirow{2}{*}{\texttt{tiny}}" in tex
    assert r"\textbf{" in tex and tex.count(r"\\") >= 4


def test_plots_are_written(tiny_results: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="matplotlib is not installed: pip install 'llmdr[plot]'")
    from llmdr.bench import plot_summary

    paths = plot_summary(summarize(read_results(tiny_results)), tmp_path)
    assert sorted(p.suffix for p in paths) == [".png", ".svg"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_params_layout(tmp_path: Path) -> None:
    sets = [str(tiny_sets(tmp_path, count=2)[1])]
    cfg = config_from_dict({
        "sets": sets, "policy": "greedy:noise=0.3", "layout": "params",
        "methods": [{"spec": "base+llmdr(rules)", "detection_window": [2, 4], "plan_length": [8]},
                    {"spec": "base+llmdr(rules)", "detection_window": [2], "plan_length": [8, 16]}],
    })
    plan = make_plan(cfg)
    assert len(plan.tasks) == 2 * 3  # DWL=2 EPL=8 is shared by both sweeps
    out = tmp_path / "p.jsonl"
    run_bench(cfg, out, workers=1, plan=plan)
    summary = summarize(read_results(out))
    assert [(r.dwl, r.epl) for r in summary.rows] == [(2, 8), (4, 8), (2, 8), (2, 16)]
    assert "| Map | Agents | Method | DWL | EPL | SR (%) | ISR (%) | EL |" in to_markdown(summary)


def test_the_report_names_each_columns_loop(tmp_path: Path) -> None:
    sets = [str(tiny_sets(tmp_path, count=1)[1])]
    cfg = config_from_dict({"sets": sets, "policy": "greedy:noise=0.3", "methods": [
        "base", {"spec": "base+llmdr(rules)", "paper": True, "label": "mine"}, "base+llmdr(rules; paper)",
        "base+llmdr(rules)"]})
    out = tmp_path / "r.jsonl"
    run_bench(cfg, out, workers=1)
    summary = summarize(read_results(out))
    assert summary.shown("mine") == "mine [paper]" and summary.shown("base+llmdr(rules; paper)") == "base+llmdr(rules; paper)"
    assert "the paper's loop: mine, base+llmdr(rules; paper)." in summary.notes
    assert ("extensions early_replan, resolve_steps=4, block_cost=10, escalate (memory 40), complete, pace: base+llmdr(rules)."
            in summary.notes)
    assert "| mine [paper] EL | mine [paper] SR |" in to_markdown(summary)


def test_a_policy_that_cannot_be_built_stops_the_run(tmp_path: Path) -> None:
    sets = [str(p) for p in tiny_sets(tmp_path, count=1)]
    cfg = config_from_flags(sets, "base,base+llmdr(rules),pibt", policy="onnx:/no/such/model.onnx")
    with pytest.raises(ValueError, match=r"base, base\+llmdr\(rules\): policy 'onnx:/no/such/model.onnx'"):
        make_plan(cfg)
