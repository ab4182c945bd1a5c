"""The model card of a trained policy, written from the training history (no torch needed)."""

from __future__ import annotations

from typing import Any

from llmdr.learned.expert import pibt_options


def _best(history: list[dict[str, Any]]) -> dict[str, Any] | None:
    if not history:
        return None
    return max(history, key=lambda e: (e["validation"]["success_rate"], -e["validation"]["mean_steps"]))


def model_card(config: Any, history: list[dict[str, Any]], command: str, export: list[str] | None = None) -> str:
    """Markdown: data, rounds, samples, wall time, validation results and the command that reproduces the model.

    Args:
        config: the :class:`~llmdr.learned.training.TrainConfig` (anything with ``to_dict``).
        history: the rounds as returned by :meth:`~llmdr.learned.training.Trainer.run`.
        command: the command line that produced it.
        export: bullet points on the exported files (size, precision and what it costs), if any.
    """
    cfg = config.to_dict()
    lines = _card_header(cfg) + _card_training(cfg, history) + (export or [])
    lines += ["", "Reproduce:", "", "```", command, "```", ""]
    return "\n".join(lines + _card_validation(cfg, history)) + "\n"


TEAM_LABELS = {"dhc": "DHC", "dcc": "DCC", "primal": "PRIMAL", "sacha": "SACHA", "eph": "EPH*"}
TEAM_INPUTS = {
    "primal": "`view` float32 `(N, 4, 10, 10)` (PRIMAL's channels) and `goal` `(N, 3)`; state `h`, `c` `(N, rnn_size)`",
    "sacha": "`obs` float32 `(N, 3, 3, 9, 9)` (SACHA's slots; the heuristic channel on the `view` scale, see below) and"
             " `positions` int64 `(N, 2)`; state `hidden` `(N, hidden_dim)`",
}
TEAM_NOTES = {
    "sacha": "- the heuristic channel (`llmdr.sacha.heuristic` metadata: `view`) is each cell's distance to the slot agent's"
             " goal minus the distance at the observer's own cell, divided by the window width (8) and clipped to [-1, 1]"
             " (1: unreachable or outside the map). SACHA as published divides the distance by the map side squared"
             " (`map`): its neighbouring cells then differ by 0.0002 to 0.001, and with it this learner stayed near"
             " accuracy 0.58 (loss 1.27) where the `view` scale reached 0.80 (loss 0.58) on the same data and budget"
             " (8 episodes, 300 gradient steps). The authors' checkpoints load with the published scale"
             " (`--policy sacha:CKPT`); a `.pth` trained by llmdr needs `--policy sacha:PATH.pth,heuristic=view`",
}


def _card_header(cfg: dict[str, Any]) -> list[str]:
    """Title, summary and the model's interface."""
    arch = cfg.get("arch", "local")
    if arch != "local":
        return _team_header(cfg, arch)
    w, h = cfg["width"] or 32, cfg["hidden"] or 128
    side = 2 * cfg["radius"] + 1
    return [
        "# llmdr local policy",
        "",
        "A local MAPF policy: each agent sees only its own window and acts on it; one small CNN+MLP is shared by"
        " all agents and run for all of them in one batched onnxruntime call.",
        "",
        "## Interface",
        f"- input `obs`: float32 `(N, {len(cfg['channels'])}, {side}, {side})`; channels `{', '.join(cfg['channels'])}` (see `llmdr.observations`)",
        "- output `logits`: float32 `(N, 5)` in `Action` order (stay, up, down, left, right)",
        f"- network: 3 unpadded 3x3 convolutions ({w // 2}, {w}, {w} channels) + MLP ({h} hidden)",
        "",
    ]


def _team_header(cfg: dict[str, Any], arch: str) -> list[str]:
    """Title and interface of a team network's card: the architecture's name, never the authors' weights."""
    label = TEAM_LABELS.get(arch, arch.upper())
    side = 2 * cfg["radius"] + 1
    extra = ", `last` float32 `(N, 5)` (one-hot previous action)" if arch in ("dcc", "eph") else ""
    inputs = TEAM_INPUTS.get(arch, f"`obs` float32 `(N, 6, {side}, {side})` (DHC's six channels){extra} and `positions` int64"
                                   " `(N, 2)`; state `hidden` `(N, hidden_dim)`")
    return [
        f"# {label} architecture, weights trained by llmdr's imitation learning",
        "",
        f"The {label} network as its authors laid it out (the published state-dict keys), with weights trained here by"
        " imitation (behaviour cloning, then DAgger). These are not the authors' weights.",
        "",
        "## Interface",
        f"- one team step: inputs {inputs} (zeros at the start)",
        "- outputs `scores` float32 `(N, 5)` in the network's action order (`llmdr.actions` metadata) and the next state"
        " (`next_<state>`): the policy carries it in its snapshot, so LLMDR's look-ahead rolls it back",
        f"- network: {label} (hidden {cfg['hidden'] or {'primal': 512}.get(arch, 256)}); the `.pth` state dicts load"
        f" strictly with `--policy {arch}:PATH.pth`",
        *([TEAM_NOTES[arch]] if arch in TEAM_NOTES else []),
        "",
    ]


def expert_line(name: str) -> str:
    """The card's line on the expert called ``name`` (see :func:`llmdr.learned.expert.check_expert`)."""
    if name == "lacam":
        return ("- expert: the next step of a LaCAM* plan (`llmdr.learned.expert.LacamExpert`: the episode planned from"
                " its start with 0.2 s of refinement, states off the plan planned again from there);")
    head = "- expert: the core's PIBT step (shortest-path preferences, dynamic priorities"
    if name == "pibt":
        return head + ", ties in `Action` order);"
    if name == "pibt-free":
        return (head + "), of equally short moves those into a cell no agent stands on first, then `Action` order"
                " (`pibt-free`);")
    q = (pibt_options(name) or {}).get("random_ties", 1.0)
    share = "at every step" if q == 1.0 else f"for each agent at a step with probability {q:g}, else in `Action` order"
    return (head + f"), ties between equally short moves drawn at random {share} (`{name}`), so the labels of tied"
            " moves split and the policy learns the split that its sampling reproduces;")


def _card_training(cfg: dict[str, Any], history: list[dict[str, Any]]) -> list[str]:
    """How the model was trained: expert, data, rounds, samples, wall time, shipped round."""
    sc, best = cfg["scenario"], _best(history)
    wall = sum(e["seconds"] for e in history)
    return [
        "## Training",
        expert_line(cfg.get("expert", "pibt")),
        "  the policy observes the same priorities as signs relative to its own (`priority` channel)"
        if cfg.get("arch", "local") == "local" else "  the team network sees its own observation only (no priorities)",
        f"- data: expert / DAgger rollouts on random maps ({sc['min_size']}-{sc['max_size']} cells a side, obstacle density "
        f"0-{sc['max_density']}) and generated warehouse layouts (share {sc['warehouse_share']}), "
        f"{min(sc['team_sizes'])}-{max(sc['team_sizes'])} agents, episodes of at most {sc['max_steps']} steps",
        f"- rounds: {len(history)} (round 0 behaviour cloning, then DAgger with beta = {cfg['beta_decay']}^round), "
        f"{cfg['episodes']} episodes a round, {cfg['epochs']} epochs a round, batch {cfg['batch_size']}, Adam lr {cfg['lr']}",
        f"- samples: {history[-1]['samples'] if history else 0} (agent, step) pairs in the final data set; " + (
            f"kept {cfg['sample_rate']} of them" if cfg.get("arch", "local") == "local" else
            f"whole episodes, unrolled {cfg.get('chunk', 8)} steps at a time from the rollout's stored state"),
        f"- wall time: {wall / 60:.1f} min on a shared 2-core CPU (seed {cfg['seed']})",
        f"- shipped weights: round {best['round'] if best else '-'} (best validation success rate); " + _acting(cfg),
    ]


def _acting(cfg: dict[str, Any]) -> str:
    """How the policy turns the network's output into actions."""
    if cfg.get("arch", "local") != "local":
        return "the policy's probabilities are the softmax of the scores (the base step takes their argmax)"
    return (f"actions sampled at temperature {cfg.get('temperature', 0)} (`llmdr.temperature` metadata; "
            "`--policy learned:temperature=0` for the argmax)")


def _card_validation(cfg: dict[str, Any], history: list[dict[str, Any]]) -> list[str]:
    """The validation table, one row per round."""
    how = f"temperature {cfg.get('temperature', 0)}" if cfg.get("arch", "local") == "local" else "greedy actions"
    lines = [f"## Validation after each round (policy alone, {how})", ""]
    if not history:
        return lines + ["", ""]
    settings = list(history[0]["validation"]["settings"])
    lines += ["| round | beta | samples | loss | accuracy | " + " | ".join(settings) + " | overall SR | mean EL | seconds |",
              "|" + "---|" * (8 + len(settings))]
    for e in history:
        v = e["validation"]
        cells = " | ".join(f"{s['success_rate']:.0%}" for s in v["settings"].values())
        lines.append(f"| {e['round']} | {e['beta']:.3f} | {e['samples']} | {e['loss']:.3f} | {e['accuracy']:.3f} | {cells} | "
                     f"{v['success_rate']:.0%} | {v['mean_steps']:.1f} | {e['seconds']:.0f} |")
    return lines
