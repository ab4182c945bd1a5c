"""Cost estimates: US dollars per million prompt and completion tokens, by model name.

The built-in table is a small, dated estimate (list prices of late 2024 / 2025); pass your
own with :func:`load_prices` (``--prices FILE.json``: ``{"model": [input, output], ...}``).
Local models (``gguf:``) and unknown names cost 0. The longest matching prefix wins, so
``gpt-4o-mini-2024-07-18`` is priced as ``gpt-4o-mini``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

Price = tuple[float, float]  # (USD per 1M prompt tokens, USD per 1M completion tokens)

DEFAULT_PRICES: Mapping[str, Price] = {
    "gpt-3.5-turbo": (0.50, 1.50),
    "gpt-4-turbo": (10.00, 30.00),
    "gpt-4o": (2.50, 10.00),
    "gpt-4o-mini": (0.15, 0.60),
    "gpt-4.1": (2.00, 8.00),
    "gpt-4.1-mini": (0.40, 1.60),
    "gpt-4.1-nano": (0.10, 0.40),
    "o3-mini": (1.10, 4.40),
    "o4-mini": (1.10, 4.40),
}


class PriceTable:
    """Looks up a model's price by the longest matching prefix of its name."""

    def __init__(self, prices: Mapping[str, Price] | None = None) -> None:
        self.prices: dict[str, Price] = dict(DEFAULT_PRICES if prices is None else prices)

    def price(self, model: str) -> Price | None:
        """The model's price, or ``None`` when no entry matches."""
        best = max((k for k in self.prices if model.startswith(k)), key=len, default=None)
        return None if best is None else self.prices[best]

    def cost(self, model: str, prompt_tokens: int, completion_tokens: int) -> float:
        """Estimated USD for one call (0 for unknown and local models)."""
        price = self.price(model)
        if price is None:
            return 0.0
        return (prompt_tokens * price[0] + completion_tokens * price[1]) / 1_000_000


def load_prices(path: str | Path, base: Mapping[str, Price] | None = None) -> PriceTable:
    """The default table (or ``base``) overridden by a JSON file ``{"model": [input, output]}``.

    Raises ``ValueError`` naming the file and the bad entry.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: invalid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{p}: expected an object {{model: [input, output]}}")
    table = dict(DEFAULT_PRICES if base is None else base)
    for model, value in doc.items():
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
            raise ValueError(f"{p}: price of {model!r} must be [input, output] USD per 1M tokens, got {value!r}")
        table[str(model)] = (float(value[0]), float(value[1]))
    return PriceTable(table)
