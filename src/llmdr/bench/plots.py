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
    """``(agents, values)`` of one column on one map; ``metric`` is ``sr`` or ``el``."""
    points = [(r.agents, getattr(r.cells[label], metric)) for r in summary.rows if r.map == map_name and label in r.cells]
    points.sort()
    return [a for a, _ in points], [v for _, v in points]


def plot_summary(summary: Summary, out_dir: str | Path, stem: str = "results") -> list[Path]:
    """Write ``STEM.png`` and ``STEM.svg``: SR (top) and EL (bottom) against agents per map.

    Only the ``map`` layout is plotted; for ``params`` nothing is written.

    Returns:
        The files written.
    """
    if summary.layout != "map" or not summary.rows:
        return []
    plt = import_pyplot()
    maps = list(dict.fromkeys(r.map for r in summary.rows))
    fig, axes = plt.subplots(2, len(maps), figsize=(3.6 * len(maps), 6.0), squeeze=False, sharex=False)
    for j, m in enumerate(maps):
        for i, (metric, name) in enumerate((("sr", "SR (%)"), ("el", "EL"))):
            ax = axes[i][j]
            for k, label in enumerate(summary.columns):
                x, y = series(summary, m, label, metric)
                if x:
                    ax.plot(x, y, linestyle=STYLES[k % len(STYLES)], marker=MARKERS[k % len(MARKERS)],
                            label=summary.shown(label))
            ax.set_xscale("log", base=2)
            agents = sorted({r.agents for r in summary.rows if r.map == m})
            ax.set_xticks(agents, [str(a) for a in agents])
            ax.set_xlabel("agents")
            ax.set_ylabel(name)
            if i == 0:
                ax.set_title(m)
                ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in FORMATS:
        p = out / f"{stem}.{fmt}"
        fig.savefig(p, dpi=150)
        paths.append(p)
    plt.close(fig)
    return paths
