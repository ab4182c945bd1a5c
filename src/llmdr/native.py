"""The optional compiled loops: ``llmdr._lacam`` (``src/llmdr/_lacam.c``, built by ``setup.py`` when
a C compiler is present) holds the LaCAM search, the PIBT step, the BFS distance field, the local
joint search, the observation windows, the lead's bounded cost field, and the learned policy's
sampling draws and window memo, and the environment's step rules. Each has a pure-Python twin with the
same results; an environment switch set to ``python`` (``LLMDR_LACAM``, ``LLMDR_PIBT``, ``LLMDR_BFS``,
``LLMDR_JOINT``, ``LLMDR_OBS``, ``LLMDR_LEAD``, ``LLMDR_NOISE``, ``LLMDR_STEP``) runs the twin instead.
"""

from __future__ import annotations

import os
from types import ModuleType

MODULE: ModuleType | None
try:
    import llmdr._lacam as MODULE
except ImportError:  # pragma: no cover - depends on the install
    MODULE = None


_DATA = getattr(os.environ, "_data", None)  # CPython's own mapping behind os.environ (encoded keys and values)
_ENCODE = getattr(os.environ, "encodekey", None)
_KEYS: dict[str, object] = {}


def _switch(name: str) -> str:
    """``os.environ.get(name, "")``, read off os.environ's own mapping where it has one: the hot loop asks
    about a switch several times per step, and the public lookup encodes the name each time."""
    if _DATA is None or _ENCODE is None:
        return os.environ.get(name, "")
    key = _KEYS.get(name)
    if key is None:
        key = _KEYS[name] = _ENCODE(name)
    raw = _DATA.get(key)
    return "" if raw is None else os.environ.get(name, "")  # set (rare): the public lookup decodes it


def native(switch: str) -> ModuleType | None:
    """The compiled module, or ``None`` when it is not built or ``$switch`` is ``python``."""
    if MODULE is None or _switch(switch).lower() == "python":
        return None
    return MODULE
