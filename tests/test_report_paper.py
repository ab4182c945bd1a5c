"""The LLMDR paper's Table 1, quoted beside our paper300 warehouse rows of its base models; the
table1 config runs the five architectures in the paper's order. Results are built by hand, so
every printed number is known."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from llmdr.bench import summarize, to_latex, to_markdown
from llmdr.bench.config import load_bench_config
from llmdr.bench.paper_tables import TABLE1, TABLE1_AGENTS, TABLE1_COLUMNS, TABLE1_SOURCE, PaperCell, table1_cell
from llmdr.bench.report import paper_markdown
from llmdr.bench.store import Results

PAPER_TEX = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "llmdr-paper.tex"
SET = "paper300/warehouse_8agents"


def _row(method: str, policy: str | None, kind: str, index: int, success: bool, steps: int,
         set_id: str = SET, agents: int = 8) -> dict[str, Any]:
    return {"kind": "episode", "key": f"{method}|{index}", "set": set_id, "map": "warehouse", "agents": agents,
            "instance": index, "method": method, "method_label": method, "method_kind": kind, "policy": policy,
            "dwl": 4, "epl": 16, "success": success, "steps": steps, "isr": 1.0 if success else 0.5,
            "lower_bound": 100, "sum_of_costs": 800, "wall_time": 0.1, "error": None}


def _report(*episodes: dict[str, Any]) -> str:
    return to_markdown(summarize(Results(headers=[], episodes=list(episodes)), layout="map"), totals=False)


DHC_PAIR = (
    _row("dhc", "dhc", "base", 0, True, 150), _row("dhc", "dhc", "base", 1, False, 512),
    _row("dhc+llmdr(rules)", "dhc", "llmdr", 0, True, 140), _row("dhc+llmdr(rules)", "dhc", "llmdr", 1, True, 160),
)


def _tex_table1() -> dict[str, dict[int, PaperCell]]:
    """Table 1 read from the paper's source: its data rows ``& N & EL & SR\\% & ...``."""
    tex = PAPER_TEX.read_text()
    body = tex.split(r"\label{tab:warehouse-neural-solvers}", 1)[1].split(r"\bottomrule", 1)[0]
    out: dict[str, dict[int, PaperCell]] = {c: {} for c in TABLE1_COLUMNS}
    for line in body.splitlines():
        cells = [re.sub(r"\\textbf\{(.*?)\}", r"\1", c).replace(r"\%", "").strip() for c in line.split("&")]
        if len(cells) == 2 + 2 * len(TABLE1_COLUMNS) and cells[1].isdigit():
            values = [c.removesuffix(r"\\").strip() for c in cells[2:]]
            for i, name in enumerate(TABLE1_COLUMNS):
                out[name][int(cells[1])] = PaperCell(float(values[2 * i]), float(values[2 * i + 1]))
    return out


def test_the_quoted_cells_are_the_papers() -> None:
    assert table1_cell("PRIMAL", 4) == PaperCell(355.80, 42)
    assert table1_cell("DHC+LLMDR", 64) == PaperCell(350.21, 83)
    assert table1_cell("EPH*+LLMDR", 4) == PaperCell(133.9, 100)
    assert table1_cell("PRIMAL+LLMDR", 8) is None and table1_cell("DHC", 128) is None
    if not PAPER_TEX.is_file():
        pytest.skip(f"the paper's source is not here ({PAPER_TEX}): only the hand-copied cells are checked")
    assert _tex_table1() == TABLE1
    assert sorted(TABLE1["SACHA"]) == list(TABLE1_AGENTS)


def test_our_cells_print_beside_the_papers_marked_as_quoted() -> None:
    lines = _report(*DHC_PAIR).splitlines()
    start = lines.index("**Beside the LLMDR paper's Table 1 (paper cells quoted)**")
    note, header, row = lines[start + 2], lines[start + 4], lines[start + 6]
    assert note.startswith(f"Columns marked (paper) are quoted, not run here: {TABLE1_SOURCE}")
    assert "dhc: the DHC architecture, weights trained by llmdr's imitation learning (llmdr's weights, not the authors')" in note
    assert "An empty cell" not in note
    assert header == ("| Map | Agents | dhc EL | dhc SR | DHC (paper) EL | DHC (paper) SR | dhc+llmdr(rules) EL | "
                      "dhc+llmdr(rules) SR | DHC+LLMDR (paper) EL | DHC+LLMDR (paper) SR |")
    assert row == "| warehouse | 8 | 331.00 | 50% | 198.82 | 91% | 150.00 | 100% | 174.19 | 99% |"


def test_no_block_without_paper300_warehouse_rows_of_a_paper_base_model() -> None:
    other_set = [{**r, "set": "paper100/warehouse_8agents"} for r in DHC_PAIR]
    assert "Table 1" not in _report(*other_set)
    greedy = [{**r, "method": r["method"].replace("dhc", "greedy"), "policy": "greedy"} for r in DHC_PAIR]
    assert "Table 1" not in _report(*greedy)
    assert paper_markdown(summarize(Results(headers=[], episodes=[_row("pibt", None, "pibt", 0, True, 120)]))) == ""


def test_columns_the_paper_lacks_are_empty_and_architectures_come_in_the_papers_order() -> None:
    text = _report(
        _row("eph:full=1", "eph:full=1", "base", 0, True, 130, "paper300/warehouse_4agents", 4),
        _row("primal+llmdr(rules)", "primal", "llmdr", 0, True, 300, "paper300/warehouse_4agents", 4),
        _row("dhc:ckpt/dhc.pth", "dhc:ckpt/dhc.pth", "base", 0, False, 512, "paper300/warehouse_4agents", 4),
    )
    lines = text.splitlines()
    start = lines.index("**Beside the LLMDR paper's Table 1 (paper cells quoted)**")
    assert lines[start + 4] == (
        "| Map | Agents | primal+llmdr(rules) EL | primal+llmdr(rules) SR | PRIMAL+LLMDR (paper) EL | "
        "PRIMAL+LLMDR (paper) SR | dhc:ckpt/dhc.pth EL | dhc:ckpt/dhc.pth SR | DHC (paper) EL | DHC (paper) SR | "
        "eph:full=1 EL | eph:full=1 SR | EPH (paper) EL | EPH (paper) SR |")
    assert lines[start + 6] == "| warehouse | 4 | 300.00 | 100% |  |  | 512.00 | 0% | 146.12 | 99% | 130.00 | 100% |  |  |"
    assert "dhc:ckpt/dhc.pth: the DHC architecture with the weights in ckpt/dhc.pth" in lines[start + 2]
    assert "An empty cell is one the paper does not have" in lines[start + 2]


def test_latex_has_the_side_by_side_table_after_ours() -> None:
    tex = to_latex(summarize(Results(headers=[], episodes=list(DHC_PAIR)), layout="map"))
    ours, quoted = tex.split(r"\end{table}")[:2]
    assert r"\multicolumn{3}{c}{dhc}" in ours
    assert (r"\multicolumn{2}{c}{dhc} & \multicolumn{2}{c}{DHC (paper)} & \multicolumn{2}{c}{dhc+llmdr(rules)} & "
            r"\multicolumn{2}{c}{DHC+LLMDR (paper)} \\") in quoted
    assert r"warehouse & 8 & 331.00 & 50\% & 198.82 & 91\% & 150.00 & 100\% & 174.19 & 99\% \\" in quoted
    assert r"\caption{Columns marked (paper) are quoted" in quoted


def test_table1_runs_the_five_architectures_in_the_papers_order_then_ours() -> None:
    cfg = load_bench_config("table1")
    assert [m.label for m in cfg.methods] == [
        "primal", "primal+llmdr(rules)", "dhc", "dhc+llmdr(rules)", "dcc", "dcc+llmdr(rules)", "sacha",
        "sacha+llmdr(rules)", "eph", "eph+llmdr(rules)", "learned", "learned+llmdr(rules)", "greedy",
        "greedy+llmdr(rules)", "pibt", "lacam"]
    assert [(m.policy, m.method) for m in cfg.methods[:4]] == [
        ("primal", "base"), ("primal", "llmdr"), ("dhc", "base"), ("dhc", "llmdr")]
    assert cfg.sets == ("paper300/warehouse_*",)
