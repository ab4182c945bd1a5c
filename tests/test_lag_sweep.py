"""benchmarks/lag_sweep.py, and the solvers table's corridor maps of other seeds and its target lines."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import lag_sweep  # noqa: E402
import solvers  # noqa: E402

import llmdr.strategies as strategies  # noqa: E402


def test_corridor_maps_of_another_seed_are_found_by_name():
    names = solvers.default_sets(1)[-6:]
    assert all("-s1" in n for n in names) and names != solvers.default_sets()[-6:]
    grid = solvers.corridor_grid(names[0].rsplit("_", 1)[0])
    assert grid is not None and grid.name == names[0].rsplit("_", 1)[0]
    assert (grid.obstacles != solvers.corridor_grid(solvers.default_sets()[-6].rsplit("_", 1)[0]).obstacles).any()
    with pytest.raises(SystemExit, match="unknown set"):
        solvers.load_set("maze-49-49-1-s1-l0.2_32agents", 1, None)


def test_a_variant_names_only_constants_of_strategies_and_fields_of_the_run_config():
    with pytest.raises(SystemExit, match="LAG_OVERR"):
        lag_sweep.check_variant({"LAG_OVERR": 1.0})
    for wrong in ("knot_agents", "method", "Policy"):
        with pytest.raises(SystemExit, match=wrong):
            lag_sweep.check_variant({wrong: 1})
    lag_sweep.check_variant({"LAG_OVER": 1.0, "STALL_STEPS": 8, "policy": "learned:temperature=0", "plan_length": 8})
    config = solvers.method_configs("lacam:time=1")["base+llmdr"]
    variant = {"LAG_OVER": 1.0, "policy": "greedy", "plan_length": 8}
    assert lag_sweep.constants(variant) == {"LAG_OVER": 1.0}
    changed = lag_sweep.variant_config(config, variant)
    assert (changed.policy, changed.plan_length, changed.detector) == ("greedy", 8, config.detector)


def test_a_variant_runs_and_the_shipped_settings_come_back(capsys):
    shipped = strategies.LAG_OVER
    name = solvers.default_sets()[-6]  # the maze, 32 agents
    run = lag_sweep.Run(name, 0, "base+llmdr", '{"LAG_OVER": 1.0}', 1, None, "lacam:time=1")
    row = lag_sweep.run_one(run)
    assert strategies.LAG_OVER == shipped
    assert row["success"] and row["steps"] > 0 and row["decisions"]["policy"] > 0
    lacam = lag_sweep.run_one(lag_sweep.Run(name, 0, "lacam", "{}", 1, None, "lacam:time=1"))
    line = lag_sweep.summary([row, lacam], name, run.variant, {0: lacam["steps"]})
    assert line.startswith(f"| {name} | `{run.variant}` | 100 |")
    assert f"{row['steps'] / lacam['steps']:.3f}" in line


def _row(set_name, index, method, steps, success=True, policy=90, planned=10):
    return {"set": set_name, "index": index, "method": method, "steps": steps, "success": success, "lacam": None,
            "decisions": {} if method == "lacam" else {"policy": policy, "planned": planned}}


def test_target_lines_judge_each_target_from_the_rows():
    rows = [_row("den312d_64agents", 0, "lacam", 100), _row("den312d_64agents", 0, "base+llmdr", 104, policy=95, planned=5),
            _row("den312d_64agents", 1, "lacam", 100), _row("den312d_64agents", 1, "base+llmdr", 108, policy=80, planned=20),
            _row("maze-49-49-1-s0-l0.1_32agents", 0, "lacam", 100),
            _row("maze-49-49-1-s0-l0.1_32agents", 0, "base+llmdr", 120, success=False)]
    lines = solvers.target_lines(rows, ["den312d_64agents", "maze-49-49-1-s0-l0.1_32agents"])
    den, maze, overall = lines[2], lines[3], lines[4]
    # EL 106 over LaCAM's 100: within 10 % but not 5 %; under the absolute bound of 124; share 87.5 %
    assert "EL 106.0" in den and "1.060" in den and "<= 1.05: NOT MET" in den
    assert "EL <= 124 (the issue's bound, 5 % over lacam3's mean): met" in den
    assert "policy share 87.5 % (>= 90 %: NOT MET)" in den
    # a failure where LaCAM succeeds: the corridor target (SR at least LaCAM's) is not met, and no ratio exists
    assert "SR 0 %" in maze and "EL over this run's LaCAM -" in maze and "NOT MET" in maze
    assert "over the 2 paper100 episodes' active agent-steps: 87.5 %" in overall
    assert solvers.target_lines([r for r in rows if r["method"] == "lacam"], ["den312d_64agents"]) == []


def test_the_paper100_sets_are_named_by_one_word():
    args = solvers.parse_args(["--sets", "paper100", "maze-49-49-1-s0-l0.1_32agents"])
    assert args.sets == solvers.default_sets()[:8] + ["maze-49-49-1-s0-l0.1_32agents"]
    assert all(s.split("_")[0] in solvers.PAPER_MAPS for s in args.sets[:8])


def test_heldout_runs_generated_instances_against_lacam(capsys):
    import heldout

    heldout.main(["--limit", "1", "--kinds", "maze2", "--workers", "1"])
    out = capsys.readouterr().out
    assert "maze2      learned" in out and "SR 100.0 %" in out and "EL/LaCAM" in out
    with pytest.raises(SystemExit):
        heldout.main(["--kinds", "lake"])
