"""From a benchmark config to the list of tasks: sets expanded, columns laid out, runs shared.

Two columns whose runs are identical (the same :class:`~llmdr.results.RunConfig` on the
same instance, e.g. two LLM methods that both fell back to the rule engine, or the
DWL 4 / EPL 16 point of both Table 3 sweeps) share one task: the episode runs once and
each column gets its row.
"""

from __future__ import annotations

import glob
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import llmdr
from llmdr.bench.config import BenchConfig, Variant, variants
from llmdr.bench.preflight import DetectorChoice
from llmdr.bench.tasks import Column, SetRef, Task, episode_key
from llmdr.instance import data_dir, resolve_set_path
from llmdr.provenance import code_fingerprint

_AGENTS_RE = re.compile(r"^(?P<map>.+?)_(?P<n>\d+)agents$")


def natural_key(text: str) -> list[Any]:
    """Sort key that orders ``x_8agents`` before ``x_16agents``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def _data_root(data: str | Path | None) -> Path | None:
    try:
        return data_dir(data)
    except FileNotFoundError:
        return None


def expand_set_specs(specs: tuple[str, ...], data: str | Path | None = None) -> list[Path]:
    """Set files for specs that are paths, ``SUBDIR/NAME`` in the data directory, or globs
    of either (each glob's matches in natural order); duplicates are dropped."""
    out: list[Path] = []
    root = _data_root(data)
    for spec in specs:
        if any(ch in spec for ch in "*?["):
            pattern = spec if spec.endswith(".json") else spec + ".json"
            found = glob.glob(pattern) or (glob.glob(str(root / pattern)) if root else [])
            if not found:
                raise FileNotFoundError(f"no instance set matches {spec!r} (data directory: {root})")
            out.extend(Path(p) for p in sorted(found, key=natural_key))
        else:
            out.append(resolve_set_path(spec, data))
    unique = dict.fromkeys(p.resolve() for p in out)
    return list(unique)


def set_ref(path: Path, limit: int | None, data: str | Path | None = None) -> SetRef:
    """A :class:`SetRef` read from the set file's header (instances are not validated here)."""
    doc = json.loads(path.read_text())
    name = str(doc.get("name", path.stem))
    root = _data_root(data)
    try:
        set_id = str(path.relative_to(root.resolve()).with_suffix("")) if root else str(path.with_suffix(""))
    except ValueError:
        set_id = str(path.with_suffix(""))
    m = _AGENTS_RE.match(name)
    map_label = m.group("map") if m else str(doc.get("map") or name)
    size = len(doc["instances"]) if limit is None else min(limit, len(doc["instances"]))
    return SetRef(set_id, str(path), map_label, int(doc["num_agents"]), size, int(doc["max_steps"]))


@dataclass(frozen=True)
class Plan:
    """Everything a run will do.

    Attributes:
        config: the config as given.
        run_config: the config with each detector replaced by the one that passed the checks.
        sets: the expanded instance sets, in table order.
        variants: the columns, in table order.
        choices: the detector chosen per ``llmdr`` method label.
        tasks: one per distinct episode.
    """

    config: BenchConfig
    run_config: BenchConfig
    sets: tuple[SetRef, ...]
    variants: tuple[Variant, ...]
    choices: dict[str, DetectorChoice]
    tasks: tuple[Task, ...]

    @property
    def rows(self) -> int:
        """Rows the whole plan writes (episodes x columns)."""
        return sum(len(t.columns) for t in self.tasks)

    def header(self) -> dict[str, Any]:
        """The ``bench`` row written at the head of each run."""
        return {
            "kind": "bench",
            "name": self.config.name,
            "digest": self.config.digest(),
            "code": code_fingerprint(),
            "llmdr": llmdr.__version__,
            "config": self.config.to_dict(),
            "sets": [s.__dict__ for s in self.sets],
            "variants": [
                {"label": v.label, "method_label": v.spec.label, "section": v.section,
                 "method": v.spec.method, "dwl": v.detection_window, "epl": v.plan_length}
                for v in self.variants
            ],
            "detectors": {k: c.__dict__ for k, c in self.choices.items()},
        }


def plan_tasks(
    config: BenchConfig, run_config: BenchConfig, choices: dict[str, DetectorChoice],
    data: str | Path | None = None, trajectory_dir: str | None = None,
) -> Plan:
    """The tasks for ``run_config`` (detectors resolved), in set-major, then column, then seed order."""
    sets = tuple(set_ref(p, run_config.limit, data) for p in expand_set_specs(run_config.sets, data))
    cols = variants(run_config)
    data_s = str(data) if data is not None else None
    tasks: dict[tuple[str, int, str], Task] = {}
    for s in sets:
        for index in range(s.size):
            for v in cols:
                for seed in run_config.seeds:
                    cfg = v.run_config(run_config.policy, seed, run_config.semantics)
                    choice = choices.get(v.spec.label)
                    col = Column(
                        v.label, v.spec.label, v.section, episode_key(s.id, index, v.label, cfg),
                        choice.requested if choice else v.spec.detector, choice.note if choice else "",
                    )
                    k = (s.id, index, cfg.digest())
                    if k in tasks:
                        old = tasks[k]
                        tasks[k] = Task(old.set, old.data, old.index, old.config, (*old.columns, col), old.bench,
                                        old.trajectory_dir)
                    else:
                        tasks[k] = Task(s, data_s, index, cfg, (col,), config.name, trajectory_dir)
    return Plan(config, run_config, sets, tuple(cols), choices, tuple(tasks.values()))
