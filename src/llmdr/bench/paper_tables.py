"""The LLMDR paper's own numbers, quoted (not run here), for reports that print ours beside them.

Source: Seo, Kim, Shin and Suh, "LLMDR: LLM-Driven Deadlock Detection and Resolution in
Multi-Agent Pathfinding", Table 1 (``tab:warehouse-neural-solvers``): EL (mean episode length, a
failed episode counts the 512-step limit) and SR (success rate, percent) of the authors' base
models alone and with LLMDR on the ``warehouse`` map, 300 instances per team size. The paper's
LLMDR columns ran a language model as the detector (it tests ``gpt-3.5-turbo`` and ``gpt-4o``;
Table 1 does not say which). EPH* is EPH's network without its inference strategies and ensemble.
The paper has no PRIMAL+LLMDR and no SACHA+LLMDR column: :func:`table1_cell` gives ``None`` there.
"""

from __future__ import annotations

from dataclasses import dataclass

TABLE1_SOURCE = ("Seo et al. (LLMDR: LLM-Driven Deadlock Detection and Resolution in Multi-Agent "
                 "Pathfinding), Table 1 (warehouse, 300 instances per size, 512 steps)")
"""Where :data:`TABLE1` comes from, as a report names it."""


@dataclass(frozen=True)
class PaperCell:
    """One method at one team size, as the paper prints it.

    Attributes:
        el: mean episode length (a failed episode counts the step limit).
        sr: success rate, percent (the paper prints whole percents).
    """

    el: float
    sr: float


TABLE1_AGENTS = (4, 8, 16, 32, 64)
"""The team sizes of Table 1, in its row order."""

TABLE1_COLUMNS = ("PRIMAL", "DHC", "DHC+LLMDR", "DCC", "DCC+LLMDR", "SACHA", "EPH*", "EPH*+LLMDR")
"""Table 1's method columns, in its order."""

TABLE1_ARCHS = {"primal": "PRIMAL", "dhc": "DHC", "dcc": "DCC", "sacha": "SACHA", "eph": "EPH*"}
"""llmdr's policy kind -> the paper's name of that base model (``eph`` without tricks is EPH*)."""


def _column(*cells: tuple[float, float]) -> dict[int, PaperCell]:
    """One Table 1 column from its (EL, SR) cells in :data:`TABLE1_AGENTS` order."""
    return {n: PaperCell(el, sr) for n, (el, sr) in zip(TABLE1_AGENTS, cells, strict=True)}


TABLE1: dict[str, dict[int, PaperCell]] = {
    "PRIMAL": _column((355.80, 42), (451.82, 18), (492.04, 8), (505.58, 4), (512.00, 0)),
    "DHC": _column((146.12, 99), (198.82, 91), (281.37, 74), (432.28, 28), (512.00, 1)),
    "DHC+LLMDR": _column((142.32, 100), (174.19, 99), (206.35, 98), (258.18, 94), (350.21, 83)),
    "DCC": _column((135.89, 99), (169.50, 96), (208.72, 90), (335.81, 58), (473.92, 14)),
    "DCC+LLMDR": _column((134.21, 100), (160.07, 99), (190.58, 96), (231.50, 93), (319.02, 74)),
    "SACHA": _column((134.59, 99), (166.72, 93), (198.72, 76), (354.33, 48), (437.29, 28)),
    "EPH*": _column((133.76, 100), (173.05, 95), (240.44, 81), (352.95, 52), (496.22, 6)),
    "EPH*+LLMDR": _column((133.9, 100), (162.20, 99), (194.42, 96), (248.18, 90), (357.72, 68)),
}
"""Table 1 of the LLMDR paper (:data:`TABLE1_SOURCE`): column name -> team size -> cell."""


def paper_column(arch: str, with_llmdr: bool) -> str:
    """The Table 1 column name of an architecture alone or with LLMDR: ``("dhc", True)`` -> ``DHC+LLMDR``.

    Args:
        arch: a key of :data:`TABLE1_ARCHS`.
        with_llmdr: the column with LLMDR.

    Returns:
        The name, also for a column the paper does not have (``PRIMAL+LLMDR``).

    Raises:
        KeyError: ``arch`` is not one of the paper's base models.
    """
    name = TABLE1_ARCHS[arch]
    return f"{name}+LLMDR" if with_llmdr else name


def table1_cell(column: str, agents: int) -> PaperCell | None:
    """The paper's cell of ``column`` at ``agents`` agents; ``None`` where the paper has none."""
    return TABLE1.get(column, {}).get(agents)
