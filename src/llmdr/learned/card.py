"""The model card of a trained policy, written from the training history (no torch needed)."""

from __future__ import annotations

from typing import Any


def _best(history: list[dict[str, Any]]) -> dict[str, Any] | None:
    if not history:
        return None
    return max(history, key=lambda e: (e["validation"]["success_rate"], -e["validation"]["mean_steps"]))


def model_card(config: Any, history: list[dict[str, Any]], command: str) -> str:
    """Markdown: data, rounds, samples, wall time, validation results and the command that reproduces the model.

    Args:
        config: the :class:`~llmdr.learned.training.TrainConfig` (anything with ``to_dict``).
        history: the rounds as returned by :meth:`~llmdr.learned.training.Trainer.run`.
        command: the command line that produced it.
    """
    cfg = config.to_dict()
    lines = _card_header(cfg) + _card_training(cfg, history) + ["", "Reproduce:", "", "```", command, "```", ""]
    return "\n".join(lines + _card_validation(cfg, history)) + "\n"


def _card_header(cfg: dict[str, Any]) -> list[str]:
    """Title, summary and the model's interface."""
    arch = cfg.get("arch", "local")
    if arch != "local":
        network = f"- network: {arch.upper()} in the published key layout (hidden {cfg['hidden'] or 256}), saved as a state dict"
    else:
        w, h = cfg["width"] or 32, cfg["hidden"] or 128
        network = f"- network: 3 unpadded 3x3 convolutions ({w // 2}, {w}, {w} channels) + MLP ({h} hidden)"
    channels = cfg["channels"] if arch == "local" else ["agents", "obstacles", "heuristic_up", "heuristic_down", "heuristic_left", "heuristic_right"]
    side = 2 * cfg["radius"] + 1
    return [
        "# llmdr local policy" if arch == "local" else f"# {arch.upper()} trained by imitation",
        "",
        "A local MAPF policy: each agent sees only its own window and acts on it; one small CNN+MLP is shared by"
        " all agents and run for all of them in one batched onnxruntime call." if arch == "local" else
        "A recurrent team policy with communication among the agents in view.",
        "",
        "## Interface",
        f"- input `obs`: float32 `(N, {len(channels)}, {side}, {side})`; channels `{', '.join(channels)}` (see `llmdr.observations`)",
        "- output `logits`: float32 `(N, 5)` in `Action` order (stay, up, down, left, right)",
        network,
        "",
    ]


def _card_training(cfg: dict[str, Any], history: list[dict[str, Any]]) -> list[str]:
    """How the model was trained: expert, data, rounds, samples, wall time, shipped round."""
    sc, best = cfg["scenario"], _best(history)
    wall = sum(e["seconds"] for e in history)
    return [
        "## Training",
        "- expert: the next step of a LaCAM* plan (`llmdr.learned.expert.LacamExpert`: the episode planned from its start"
        " with 0.2 s of refinement, states off the plan planned again from there);"
        if cfg.get("expert", "pibt") == "lacam" else
        "- expert: the core's PIBT step (shortest-path preferences, dynamic priorities, ties in `Action` order);",
        "  the policy observes the same priorities as signs relative to its own (`priority` channel)"
        if cfg.get("arch", "local") == "local" else "  the team network sees the six DHC channels only",
        f"- data: expert / DAgger rollouts on random maps ({sc['min_size']}-{sc['max_size']} cells a side, obstacle density "
        f"0-{sc['max_density']}) and generated warehouse layouts (share {sc['warehouse_share']}), "
        f"{min(sc['team_sizes'])}-{max(sc['team_sizes'])} agents, episodes of at most {sc['max_steps']} steps",
        f"- rounds: {len(history)} (round 0 behaviour cloning, then DAgger with beta = {cfg['beta_decay']}^round), "
        f"{cfg['episodes']} episodes a round, {cfg['epochs']} epochs a round, batch {cfg['batch_size']}, Adam lr {cfg['lr']}",
        f"- samples: {history[-1]['samples'] if history else 0} in the final data set; kept {cfg['sample_rate']} of the (agent, step) pairs",
        f"- wall time: {wall / 60:.1f} min on a shared 2-core CPU (seed {cfg['seed']})",
        f"- shipped weights: round {best['round'] if best else '-'} (best validation success rate); actions sampled at "
        f"temperature {cfg.get('temperature', 0)} (`llmdr.temperature` metadata; `--policy learned:temperature=0` for the argmax)",
    ]


def _card_validation(cfg: dict[str, Any], history: list[dict[str, Any]]) -> list[str]:
    """The validation table, one row per round."""
    lines = [f"## Validation after each round (policy alone, temperature {cfg.get('temperature', 0)})", ""]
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
