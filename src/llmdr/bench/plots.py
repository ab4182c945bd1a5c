"""Plots of SR and EL against the number of agents, one panel per map (extra ``llmdr[plot]``).

matplotlib is imported when a plot is made, never when llmdr is imported, and always
with the non-interactive Agg backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from llmdr.bench.report import Summary

FORMATS = ("png", "svg")
STYLES = ("-", "--", ":", "-.")  # line styles by column, so identical series stay visible
MARKERS = ("o", "s", "^", "D", "v", "P")
LB_LABEL = "LB (makespan lower bound)"
REFERENCE_PREFIX = "lacam"
"""Columns whose label starts with this are drawn as a reference (black, dash-dot, crosses)."""


def import_pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend, or an ``ImportError`` saying how to install it."""
    try:
        import matplotlib
    except ImportError:
        raise ImportError("plots need matplotlib: pip install 'llmdr[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def series(summary: Summary, map_name: str, label: str, metric: str) -> tuple[list[int], list[float]]:
    """``(agents, values)`` of one column on one map; ``metric`` is ``sr``, ``el`` or ``n`` (episodes counted)."""
    points = [(r.agents, getattr(r.cells[label], metric)) for r in summary.rows if r.map == map_name and label in r.cells]
    points.sort()
    return [a for a, _ in points], [v for _, v in points]


def lower_bounds(summary: Summary, map_name: str) -> tuple[list[int], list[float]]:
    """``(agents, mean makespan lower bound)`` of one map's sets that record one."""
    points = sorted((r.agents, r.lower_bound) for r in summary.rows if r.map == map_name and r.lower_bound is not None)
    return [a for a, _ in points], [float(v) for _, v in points]


def line_style(k: int, label: str) -> dict[str, Any]:
    """Matplotlib keywords of column ``k``: its own line style and marker, hollow and smaller for later
    columns so that coinciding series stay visible; a LaCAM column is the black reference line."""
    if label.startswith(REFERENCE_PREFIX):
        return {"color": "black", "linestyle": "-.", "marker": "x", "markersize": 7, "linewidth": 1.4}
    return {"linestyle": STYLES[k % len(STYLES)], "marker": MARKERS[k % len(MARKERS)], "markersize": max(4.0, 9.0 - 1.5 * k),
            "fillstyle": "full" if k == 0 else "none", "markeredgewidth": 1.3, "linewidth": 1.5}


def counts_note(summary: Summary, map_name: str) -> tuple[str, bool]:
    """The instances behind each point of a map's panels: ``("n=100 per point", False)`` when every point
    has the same count, else ``("n per point marked", True)`` (then each point is annotated)."""
    ns = {n for label in summary.columns for n in series(summary, map_name, label, "n")[1]}
    if len(ns) == 1:
        return f"n={ns.pop()} per point", False
    return "n per point marked", True


def _panel(ax: Any, summary: Summary, map_name: str, metric: str, annotate: bool) -> None:
    for k, label in enumerate(summary.columns):
        x, y = series(summary, map_name, label, metric)
        if not x:
            continue
        ax.plot(x, y, label=summary.shown(label), **line_style(k, label))
        if annotate:
            for a, v, n in zip(x, y, series(summary, map_name, label, "n")[1], strict=True):
                ax.annotate(f"n={n}", (a, v), textcoords="offset points", xytext=(4, 4), fontsize=6, alpha=0.8)
    if metric == "el":
        x, y = lower_bounds(summary, map_name)
        if x:
            ax.plot(x, y, color="grey", linestyle=(0, (1, 1)), linewidth=1.8, label=LB_LABEL)


def summary_figure(summary: Summary) -> Any:
    """The figure of :func:`plot_summary` (SR on top, EL with the LB line below; one column per map),
    or ``None`` when there is nothing to plot."""
    if summary.layout != "map" or not summary.rows:
        return None
    plt = import_pyplot()
    maps = list(dict.fromkeys(r.map for r in summary.rows))
    fig, axes = plt.subplots(2, len(maps), figsize=(3.8 * len(maps), 6.2), squeeze=False, sharex=False)
    for j, m in enumerate(maps):
        note, annotate = counts_note(summary, m)
        for i, (metric, name) in enumerate((("sr", "SR (%)"), ("el", "EL"))):
            ax = axes[i][j]
            _panel(ax, summary, m, metric, annotate)
            ax.set_xscale("log", base=2)
            agents = sorted({r.agents for r in summary.rows if r.map == m})
            ax.set_xticks(agents, [str(a) for a in agents])
            ax.set_xlabel("agents")
            ax.set_ylabel(name)
            if i == 0:
                ax.set_title(f"{m}\n({note})", fontsize=10)
                ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
    handles, labels = axes[1][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


def plot_summary(summary: Summary, out_dir: str | Path, stem: str = "results") -> list[Path]:
    """Write ``STEM.png`` and ``STEM.svg``: SR (top) and EL (bottom) against agents per map.

    The EL panels carry the sets' mean makespan lower bound (LB) as a grey dotted line; a LaCAM
    column is drawn as a black dash-dot reference; each panel says how many instances a point
    averages (``n=...``). Only the ``map`` layout is plotted; for ``params`` nothing is written.

    Returns:
        The files written.
    """
    fig = summary_figure(summary)
    if fig is None:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in FORMATS:
        p = out / f"{stem}.{fmt}"
        fig.savefig(p, dpi=150)
        paths.append(p)
    import_pyplot().close(fig)
    return paths
