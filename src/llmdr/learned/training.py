"""Imitation training of llmdr's local policy: behaviour cloning of PIBT, then DAgger rounds.

Round 0 rolls the expert out on sampled instances; each later round rolls out a mixture
of expert and learner (expert with probability ``beta_decay ** round``), labels every
visited state with the expert's move, adds the samples to the data set and trains on
all of it. After every round the learner alone is validated on a fixed instance set,
a checkpoint is written (``checkpoint.pt`` and the round's data shard), and the best
model so far is exported to ONNX. ``resume=True`` continues after the last finished round.

Needs the ``train`` extra (torch, onnx).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np
import torch
from torch import nn

from llmdr.api import run_episode
from llmdr.instance import Instance
from llmdr.learned.expert import check_expert, make_expert
from llmdr.learned.export import export_onnx
from llmdr.learned.local_net import LocalNet, LocalNetConfig
from llmdr.learned.local_policy import LocalPolicy
from llmdr.learned.onnx_policy import OnnxPolicy
from llmdr.learned.rollouts import RolloutConfig, Samples, dequantise, rollout_samples
from llmdr.learned.scenarios import ScenarioConfig, sample_instance, validation_instances
from llmdr.observations import CHANNELS, DHC_CHANNELS, ObservationSpec
from llmdr.policies import Policy
from llmdr.results import RunConfig

Log = Callable[[str], None]
ARCHS = ("local", "dhc", "dcc", "primal", "sacha", "eph")  # local: llmdr's own network; the rest: team networks


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run (stored in the checkpoint and the model card).

    Attributes:
        seed: seed of instance sampling, mixing, sampling and initial weights.
        rounds: DAgger rounds including round 0 (behaviour cloning).
        episodes: episodes rolled out per round.
        epochs: passes over the aggregated data per round.
        batch_size: samples per gradient step.
        lr: Adam learning rate.
        weight_decay: Adam weight decay.
        beta_decay: round ``k >= 1`` executes the expert's move with probability ``beta_decay ** k``.
        sample_rate: fraction of non-trivial (agent, step) samples kept.
        max_samples: cap of the aggregated data set (the oldest samples are dropped).
        time_budget: seconds this invocation may run; no round starts that would not fit.
        radius: observation radius.
        channels: observation channels.
        width: convolution channels (local: 32; dhc: ``cnn_channel``, sacha: ``hidden_channels``, 128; unused by
            dcc, eph, primal); ``None``: the default.
        hidden: hidden units (local: the MLP's, 128; dhc / dcc / eph / sacha: ``hidden_dim``, 256; primal:
            ``rnn_size``, 512); ``None``: the default.
        val_per_setting: validation instances per setting (5 settings).
        tiny_validation: validate on two small random maps instead (smoke tests).
        threads: torch threads.
        scenario: the training instance distribution.
        arch: ``local`` (llmdr's own network, exported to ONNX), or a team network (``dhc``, ``dcc``,
            ``primal``, ``sacha``, ``eph``: recurrent, saved as state dicts in the published key layout, see
            :mod:`llmdr.learned.team_learning`).
        chunk: steps unrolled per gradient step for the team networks (from the rollout's stored state).
        grad_clip: clip the gradient norm to this; ``None``: 1.0 for the team networks (their recurrent
            unrolls diverge without it at lr 2e-3: SACHA reaches NaN within two quick rounds), off for ``local``.
        team_batches: team networks: gradient steps (chunks drawn at random from all the data) per epoch; 0: every
            chunk once (a team step costs tens of times a local sample, so long runs cap it).
        temperature: the local learner samples its actions at this temperature in rollouts and
            validation, and the exported model records it (``llmdr.temperature``) as the one to run
            it with; 0 is the argmax.
        expert: ``pibt`` (one PIBT step, ties between equally short moves in ``Action`` order), ``pibt-random``
            (the same, ties drawn at random; ``pibt-random:Q``: each agent's with probability ``Q``, see
            :class:`~llmdr.learned.expert.PibtExpert`) or ``lacam`` (the next step of a LaCAM* plan, see
            :class:`~llmdr.learned.expert.LacamExpert`).
    """

    seed: int = 0
    rounds: int = 6
    episodes: int = 120
    epochs: int = 3
    batch_size: int = 512
    lr: float = 2e-3
    weight_decay: float = 1e-5
    beta_decay: float = 0.5
    sample_rate: float = 0.35
    max_samples: int = 1_500_000
    time_budget: float = 2700.0
    radius: int = 4
    channels: tuple[str, ...] = CHANNELS
    width: int | None = None
    hidden: int | None = None
    val_per_setting: int = 4
    tiny_validation: bool = False
    threads: int = 1
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    arch: str = "local"
    chunk: int = 8
    team_batches: int = 0
    grad_clip: float | None = None
    temperature: float = 1.0
    expert: str = "pibt"

    def __post_init__(self) -> None:
        if self.arch not in ARCHS:
            raise ValueError(f"arch must be one of {ARCHS}, got {self.arch!r}")
        check_expert(self.expert)
        if self.team_batches < 0:
            raise ValueError(f"team_batches must be >= 0, got {self.team_batches}")
        for name in ("rounds", "episodes", "epochs", "batch_size", "max_samples", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 < self.beta_decay <= 1.0:
            raise ValueError(f"beta_decay must be in (0, 1], got {self.beta_decay}")
        if self.temperature < 0:
            raise ValueError(f"temperature must be >= 0, got {self.temperature}")
        if self.time_budget <= 0:
            raise ValueError(f"time_budget must be positive, got {self.time_budget}")

    @property
    def spec(self) -> ObservationSpec:
        """The observation: ``channels`` for ``local``; DHC's six channels, free outside the map, for the team networks
        (PRIMAL and SACHA build their own, see :mod:`llmdr.learned.team_obs`)."""
        if self.arch == "local":
            return ObservationSpec(self.radius, self.channels)
        return ObservationSpec(self.radius, DHC_CHANNELS, outside_is_obstacle=False)

    @property
    def clip(self) -> float:
        """The gradient-norm clip in force (0: none)."""
        if self.grad_clip is not None:
            return self.grad_clip
        return 0.0 if self.arch == "local" else 1.0

    @property
    def net_width(self) -> int:
        return self.width or (32 if self.arch == "local" else 128)

    @property
    def net_hidden(self) -> int:
        return self.hidden or {"local": 128, "primal": 512}.get(self.arch, 256)

    @property
    def net(self) -> LocalNetConfig:
        return LocalNetConfig(len(self.spec.channels), self.radius, self.net_width, self.net_hidden)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["channels"] = list(self.channels)
        d["scenario"]["team_sizes"] = list(self.scenario.team_sizes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        d = dict(d)
        sc = dict(d.pop("scenario", {}))
        if "team_sizes" in sc:
            sc["team_sizes"] = tuple(sc["team_sizes"])
        d["channels"] = tuple(d.get("channels", CHANNELS))
        return cls(**d, scenario=ScenarioConfig(**sc))


def evaluate(policy: Policy, instances: list[Any]) -> dict[str, Any]:
    """Success rate and mean episode length of ``policy`` alone, overall and per setting."""
    per: dict[str, list[tuple[bool, int]]] = {}
    for inst in instances:
        r = run_episode(inst, RunConfig(method="base", policy=policy.name), policy=policy).result
        setting = inst.name.rsplit("-", 1)[0].removeprefix("val-")
        per.setdefault(setting, []).append((r.success, r.steps))
    rows = [x for v in per.values() for x in v]
    return {
        "success_rate": float(np.mean([s for s, _ in rows])),
        "mean_steps": float(np.mean([e for _, e in rows])),
        "settings": {k: {"success_rate": float(np.mean([s for s, _ in v])), "mean_steps": float(np.mean([e for _, e in v]))}
                     for k, v in per.items()},
    }


@contextmanager
def _bar(enabled: bool, description: str, total: int) -> Iterator[Callable[[int], None]]:
    if not enabled:
        yield lambda n: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), transient=True) as prog:
        task = prog.add_task(description, total=total)
        yield lambda n: prog.advance(task, n)


class Learner(Protocol):
    """What the round loop needs from a trainable network (llmdr's local net, or a DHC/DCC team net)."""

    @property
    def model(self) -> nn.Module: ...

    def policy(self) -> Policy:
        """The current weights as a policy, for rollouts and validation."""
        ...

    def collect(self, instance: Instance, config: RolloutConfig, rng: np.random.Generator) -> tuple[Any, bool]:
        """One rollout's labelled data and whether the episode succeeded."""
        ...

    def merge(self, parts: list[Any], limit: int) -> Any:
        """Concatenate data (keeping at most ``limit`` samples, the newest)."""
        ...

    def size(self, data: Any) -> int: ...

    def save_shard(self, path: Path, data: Any) -> None: ...

    def load_shard(self, path: Path) -> Any: ...

    def batches(self, data: Any, rng: np.random.Generator) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """One epoch of ``(logits (B, 5), labels (B,))`` with gradients, in random order."""
        ...

    def num_batches(self, data: Any) -> int: ...

    def export(self, path: Path, metadata: dict[str, str]) -> Path:
        """Write the model for inference (``.onnx`` or a ``.pth`` state dict); returns the file written."""
        ...


class LocalLearner:
    """llmdr's :class:`LocalNet`: per-sample data, ONNX export, rollouts through onnxruntime."""

    suffix = ".onnx"

    def __init__(self, config: TrainConfig, out: Path) -> None:
        self.config, self.out, self.spec = config, out, config.spec
        self.model = LocalNet(config.net)

    def policy(self) -> Policy:
        """The current weights as the ONNX policy that would ship (one onnxruntime thread: fast, and
        no contention with torch's thread pool on a shared machine)."""
        path = export_onnx(self.model, self.spec, self.out / "current.onnx")
        return OnnxPolicy(path, name="learner", temperature=self.config.temperature)

    def collect(self, instance: Instance, config: RolloutConfig, rng: np.random.Generator) -> tuple[Samples, bool]:
        learner = self._learner
        return rollout_samples(instance, learner, config, rng, expert=make_expert(self.config.expert, self.config.seed))

    def start_round(self) -> None:
        self._learner = cast(LocalPolicy, self.policy())

    def merge(self, parts: list[Samples], limit: int) -> Samples:
        data = Samples.concat(parts, self.spec)
        return data if len(data) <= limit else Samples(data.obs[-limit:], data.labels[-limit:])

    def size(self, data: Samples) -> int:
        return len(data)

    def save_shard(self, path: Path, data: Samples) -> None:
        np.savez(path, obs=data.obs, labels=data.labels)

    def load_shard(self, path: Path) -> Samples:
        with np.load(path) as z:
            return Samples(z["obs"], z["labels"])

    def num_batches(self, data: Samples) -> int:
        return (len(data) + self.config.batch_size - 1) // self.config.batch_size

    def batches(self, data: Samples, rng: np.random.Generator) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        order = rng.permutation(len(data))
        labels = torch.from_numpy(data.labels)
        for start in range(0, len(order), self.config.batch_size):
            idx = np.sort(order[start:start + self.config.batch_size])
            yield self.model(torch.from_numpy(dequantise(data.obs[idx], self.spec))), labels[idx]

    def export(self, path: Path, metadata: dict[str, str]) -> Path:
        return export_onnx(self.model, self.spec, path, {"llmdr.temperature": str(self.config.temperature), **metadata})


def make_learner(config: TrainConfig, out: Path) -> Learner:
    """The learner of ``config.arch``."""
    if config.arch == "local":
        return LocalLearner(config, out)
    from llmdr.learned.team_learning import TeamLearner

    return TeamLearner(config, out)


class Trainer:
    """Runs (or resumes) the imitation training described by a :class:`TrainConfig`.

    Args:
        config: the settings.
        out_dir: checkpoints, data shards, ``history.json``, ``model.onnx`` (latest) and
            ``best.onnx`` (best validation so far; ``.pth`` for ``dhc`` / ``dcc``) go here.
        progress: show progress bars.
        log: where one-line round summaries go.
    """

    def __init__(self, config: TrainConfig, out_dir: str | Path, progress: bool = True, log: Log = print) -> None:
        self.config = config
        self.out = Path(out_dir)
        self.progress = progress
        self.log = log
        torch.manual_seed(config.seed)
        self.learner = make_learner(config, self.out)
        self.model = self.learner.model
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        self.history: list[dict[str, Any]] = []
        self.shards: list[Any] = []
        self.best: tuple[float, float] = (-1.0, float("inf"))
        self.extra_metadata: dict[str, str] = {}

    # -- checkpoints -------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.out / "checkpoint.pt"

    def _shard_path(self, rnd: int) -> Path:
        return self.out / "data" / f"round_{rnd:02d}.npz"

    def _save(self) -> None:
        state = {"config": self.config.to_dict(), "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                 "history": self.history, "best": list(self.best)}
        tmp = self.checkpoint_path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self.checkpoint_path)
        (self.out / "history.json").write_text(json.dumps({"config": self.config.to_dict(), "rounds": self.history}, indent=1))

    def _load(self) -> None:
        state = torch.load(self.checkpoint_path, weights_only=False)
        saved = TrainConfig.from_dict(state["config"])
        same = (saved.arch, saved.net, saved.spec) == (self.config.arch, self.config.net, self.config.spec)
        if not same:
            raise ValueError(f"{self.checkpoint_path}: the checkpoint's network/observation differ from this run's settings")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.history = list(state["history"])
        self.best = (float(state["best"][0]), float(state["best"][1]))
        self.shards = [self.learner.load_shard(self._shard_path(e["round"])) for e in self.history]

    # -- one round ---------------------------------------------------------------------
    def _collect(self, rnd: int, deadline: float) -> tuple[Any, float]:
        cfg = self.config
        rng = np.random.default_rng((cfg.seed, rnd))
        beta = 1.0 if rnd == 0 else cfg.beta_decay**rnd
        rollout_cfg = RolloutConfig(beta=beta, sample_rate=cfg.sample_rate)
        getattr(self.learner, "start_round", lambda: None)()
        parts, wins = [], []
        with _bar(self.progress, f"round {rnd}: rollouts (beta {beta:.2f})", cfg.episodes) as advance:
            for _ in range(cfg.episodes):
                data, ok = self.learner.collect(sample_instance(rng, cfg.scenario), rollout_cfg, rng)
                parts.append(data)
                wins.append(ok)
                advance(1)
                if time.monotonic() > deadline:
                    break
        return self.learner.merge(parts, 1 << 62), float(np.mean(wins)) if wins else 0.0

    def fit(self, data: Any, epochs: int, rng: np.random.Generator, deadline: float) -> tuple[float, float, float]:
        """Train on ``data``; returns (first-batch loss, mean loss of the last epoch, its accuracy)."""
        self.model.train()
        loss_fn = nn.CrossEntropyLoss()
        clip = self.config.clip
        first = float("nan")
        losses: list[float] = []
        correct = seen = 0
        with _bar(self.progress, "training", epochs * self.learner.num_batches(data)) as advance:
            for _ in range(epochs):
                losses, correct, seen = [], 0, 0
                for logits, y in self.learner.batches(data, rng):
                    loss = loss_fn(logits, y)
                    self.optimizer.zero_grad()
                    loss.backward()
                    if clip:
                        nn.utils.clip_grad_norm_(self.model.parameters(), clip)
                    self.optimizer.step()
                    losses.append(float(loss.detach()))
                    correct += int((logits.argmax(1) == y).sum())
                    seen += len(y)
                    first = losses[0] if first != first else first
                    advance(1)
                    if time.monotonic() > deadline:
                        break
                if time.monotonic() > deadline:
                    break
        self.model.eval()
        return first, float(np.mean(losses)) if losses else float("nan"), correct / max(1, seen)

    def _round(self, rnd: int, deadline: float) -> dict[str, Any]:
        t0 = time.monotonic()
        new, rollout_sr = self._collect(rnd, deadline)
        self._shard_path(rnd).parent.mkdir(parents=True, exist_ok=True)
        self.learner.save_shard(self._shard_path(rnd), new)
        self.shards.append(new)
        data = self.learner.merge(self.shards, self.config.max_samples)
        first, loss, acc = self.fit(data, self.config.epochs, np.random.default_rng((self.config.seed, rnd, 1)), deadline)
        val = evaluate(self.learner.policy(), self._val)
        return {"round": rnd, "beta": 1.0 if rnd == 0 else self.config.beta_decay**rnd, "rollout_success_rate": rollout_sr,
                "new_samples": self.learner.size(new), "samples": self.learner.size(data), "first_loss": first, "loss": loss,
                "accuracy": acc, "validation": val, "seconds": time.monotonic() - t0}

    def _export(self, entry: dict[str, Any]) -> None:
        meta = {"llmdr.train.round": str(entry["round"]), "llmdr.train.val_success_rate": f"{entry['validation']['success_rate']:.3f}",
                **self.extra_metadata}
        suffix = getattr(self.learner, "suffix", ".onnx")
        self.learner.export(self.out / f"model{suffix}", meta)
        self.learner.export(self.out / "rounds" / f"round_{entry['round']:02d}{suffix}", meta)
        score = (entry["validation"]["success_rate"], -entry["validation"]["mean_steps"])
        if score > (self.best[0], -self.best[1]):
            self.best = (score[0], -score[1])
            self.learner.export(self.out / f"best{suffix}", meta)

    # -- the whole run -----------------------------------------------------------------
    def run(self, resume: bool = False) -> list[dict[str, Any]]:
        """Train until ``rounds`` are done or the time budget is spent; returns the history."""
        torch.set_num_threads(self.config.threads)
        torch.set_flush_denormal(True)  # denormal weights of dead units slow CPU arithmetic many times over
        self.out.mkdir(parents=True, exist_ok=True)
        if resume and self.checkpoint_path.is_file():
            self._load()
            self.log(f"resuming after round {self.history[-1]['round'] if self.history else -1}")
        self._val = validation_instances(per_setting=self.config.val_per_setting, tiny=self.config.tiny_validation)
        deadline = time.monotonic() + self.config.time_budget
        for rnd in range(len(self.history), self.config.rounds):
            last = self.history[-1]["seconds"] if self.history else 0.0
            if self.history and time.monotonic() + last > deadline:
                self.log(f"time budget: stopping before round {rnd}")
                break
            entry = self._round(rnd, deadline)
            self.history.append(entry)
            self._export(entry)
            self._save()
            v = entry["validation"]
            self.log(f"round {rnd}: {entry['samples']} samples, loss {entry['loss']:.3f}, acc {entry['accuracy']:.3f}, "
                     f"val SR {v['success_rate']:.2f} EL {v['mean_steps']:.1f} ({entry['seconds']:.0f}s)")
            if time.monotonic() > deadline:
                self.log("time budget spent")
                break
        return self.history


def quick_config(**overrides: Any) -> TrainConfig:
    """A tiny run for smoke tests: small maps, few agents, seconds of work (team networks at width 16, hidden 32
    unless ``width`` / ``hidden`` are given)."""
    if overrides.get("arch", "local") != "local":
        overrides = {**overrides, "width": overrides.get("width") or 16, "hidden": overrides.get("hidden") or 32}
    base = TrainConfig(rounds=2, episodes=4, epochs=2, batch_size=128, time_budget=60.0, val_per_setting=1, tiny_validation=True, threads=1,
                       scenario=ScenarioConfig(min_size=10, max_size=14, team_sizes=(2, 4), warehouse_share=0.0, max_steps=48))
    return replace(base, **overrides)
