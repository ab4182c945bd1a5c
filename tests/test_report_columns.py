"""Report columns: ISR beside SR in every layout and format; rows count distinct deadlocked agents
and involvements apart. Results are built by hand, so every printed number is known."""

from __future__ import annotations

import csv
import io
from typing import Any

from llmdr.bench import summarize, to_csv, to_latex, to_markdown
from llmdr.bench.report import fmt_sr
from llmdr.bench.store import Results
from llmdr.bench.tasks import result_fields
from llmdr.results import EpisodeResult


def _row(method: str, index: int, success: bool, steps: int, isr: float | None, **extra: Any) -> dict[str, Any]:
    row = {"kind": "episode", "key": f"{method}|{index}", "set": "s/a4", "map": "m", "agents": 4, "instance": index,
           "method": method, "method_label": method, "dwl": 4, "epl": 16, "success": success, "steps": steps,
           "lower_bound": 10, "sum_of_costs": 40, "wall_time": 0.1, "error": None, **extra}
    if isr is not None:
        row["isr"] = isr
    return row


def _results(*episodes: dict[str, Any]) -> Results:
    return Results(headers=[], episodes=list(episodes))


MAP = _results(
    _row("base", 0, False, 64, 0.5), _row("base", 1, False, 64, 0.75),
    _row("llmdr", 0, True, 20, 1.0), _row("llmdr", 1, True, 30, 1.0),
)


def test_map_layout_has_isr_beside_sr_in_markdown_csv_and_latex() -> None:
    summary = summarize(MAP, layout="map")
    cells = summary.rows[0].cells
    assert (cells["base"].sr, cells["base"].isr) == (0.0, 62.5)
    assert (cells["llmdr"].sr, cells["llmdr"].isr) == (100.0, 100.0)
    md = to_markdown(summary, totals=False).splitlines()
    assert md[0] == "| Map | Agents | LB | base EL | base SR | base ISR | llmdr EL | llmdr SR | llmdr ISR |"
    assert md[2] == "| m | 4 | 10.00 | 64.00 | 0% | 62.5% | **25.00** | **100%** | **100%** |"
    table = list(csv.reader(io.StringIO(to_csv(summary))))
    assert table[1] == ["m", "4", "10.00", "64.00", "0", "62.5", "25.00", "100", "100"]
    tex = to_latex(summary)
    assert r"\begin{tabular}{@{}ccccccccc@{}}" in tex
    assert r"\multicolumn{3}{c}{base} & \multicolumn{3}{c}{llmdr}" in tex
    assert r"\cmidrule(lr){4-6} \cmidrule(lr){7-9}" in tex
    assert r" & & & EL & SR & ISR & EL & SR & ISR \\" in tex


def test_isr_is_bold_where_it_is_best_even_when_sr_ties() -> None:
    results = _results(_row("a", 0, False, 64, 0.25), _row("b", 0, False, 64, 0.5))
    md = to_markdown(summarize(results, layout="map"), totals=False).splitlines()
    assert md[2] == "| m | 4 | 10.00 | **64.00** | **0%** | 25% | **64.00** | **0%** | **50%** |"


def test_params_layout_has_an_isr_column() -> None:
    summary = summarize(MAP, layout="params")
    md = to_markdown(summary, totals=False).splitlines()
    assert md[0] == "| Map | Agents | Method | DWL | EPL | SR (%) | ISR (%) | EL |"
    assert md[2] == "| m | 4 | base | 4 | 16 | 0 | 62.5 | 64.00 |"
    assert md[3] == "| m | 4 | llmdr | 4 | 16 | **100** | **100** | **25.00** |"


def test_rows_written_before_isr_print_a_dash() -> None:
    results = _results(_row("base", 0, True, 20, None), _row("llmdr", 0, True, 18, 1.0))
    md = to_markdown(summarize(results, layout="map"), totals=False).splitlines()
    assert md[2] == "| m | 4 | 10.00 | 20.00 | **100%** | - | **18.00** | **100%** | **100%** |"


def test_a_share_below_100_is_never_printed_as_100() -> None:
    assert [fmt_sr(v) for v in (100.0, 99.96, 99.94, 62.5, 0.0, float("nan"))] == [
        "100%", "99.9%", "99.9%", "62.5%", "0%", "-"]


def test_a_bench_row_counts_distinct_agents_and_involvements_apart() -> None:
    result = EpisodeResult("i", 8, False, 64, 300, None, 20, isr=0.625, detection_loops=9, deadlocks=3,
                           deadlocked_agents=4, involvements=7)
    row = result_fields(result, None)
    assert (row["isr"], row["deadlocked_agents"], row["involvements"], row["deadlocks"]) == (0.625, 4, 7, 3)
    assert "agents_involved" not in row


def test_plots_carry_the_lower_bound_the_counts_and_distinct_styles() -> None:
    import pytest

    pytest.importorskip("matplotlib", reason="matplotlib is not installed: pip install 'llmdr[plot]'")
    from llmdr.bench.plots import LB_LABEL, summary_figure

    rows = [_row(m, i, True, 20, 1.0, set=f"s/a{a}", agents=a, lower_bound=10 + a + i, method_label=m, key=f"{m}|{a}|{i}")
            for a in (4, 8) for m in ("base", "llmdr", "lacam") for i in range(2)]
    fig = summary_figure(summarize(_results(*rows), layout="map"))
    (sr_ax,), (el_ax,) = fig.axes[:1], fig.axes[1:2]
    assert sr_ax.get_title() == "m\n(n=2 per point)"
    lines = {ln.get_label(): ln for ln in el_ax.get_lines()}
    assert list(lines) == ["base", "llmdr", "lacam", LB_LABEL]
    assert lines[LB_LABEL].get_xdata().tolist() == [4, 8] and lines[LB_LABEL].get_ydata().tolist() == [14.5, 18.5]
    assert [lines[k].get_ydata().tolist() for k in ("base", "llmdr", "lacam")] == [[20.0, 20.0]] * 3  # they coincide ...
    styles = {(ln.get_linestyle(), ln.get_marker(), ln.get_fillstyle(), ln.get_markersize()) for ln in lines.values()}
    assert len(styles) == 4  # ... and are still told apart
    assert lines["lacam"].get_color() == "black"

    uneven = summarize(_results(*rows[:-1]), layout="map")  # lacam has one episode on s/a8
    ax = summary_figure(uneven).axes[0]
    assert ax.get_title() == "m\n(n per point marked)"
    assert sorted(t.get_text() for t in ax.texts).count("n=1") == 1


def test_pogema_sets_get_the_published_csr_marked_as_quoted() -> None:
    from llmdr.bench.report import Row, Summary, quoted_markdown
    from llmdr.integrations.pogema import PUBLISHED_CSR

    pogema = Row("sets/pogema_warehouse_192agents", "pogema_warehouse", 192, None, {})
    paper = Row("paper100/warehouse_64agents", "warehouse", 64, None, {})
    text = quoted_markdown(Summary("t", "map", ("base",), (pogema, paper)))
    rows = [line for line in text.splitlines() if "(quoted)" in line]
    assert len(rows) == sum(192 in v for v in PUBLISHED_CSR["warehouse"].values())
    assert "| pogema_warehouse | 192 | MAPF-GPT-DDG-2M (quoted) | 0.56 |" in rows
    assert "quoted (not run here)" in text
    assert quoted_markdown(Summary("t", "map", ("base",), (paper,))) == ""


def test_the_legend_names_the_policy_it_ran_under() -> None:
    from llmdr.bench.report import _policy_text

    honest = "DCC architecture, weights trained by llmdr's imitation learning"
    assert _policy_text({"policy": "dcc", "policy_name": honest}) == f"dcc ({honest})"
    assert _policy_text({"policy": "learned", "policy_name": "learned"}) == "learned"
    assert _policy_text({"policy": "learned:seed=0,temperature=1.0", "policy_name": "learned"}) == "learned:seed=0,temperature=1.0"
    assert _policy_text({"policy": "greedy"}) == "greedy"
