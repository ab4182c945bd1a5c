"""LaCAM's first-solution time and EL against the lower bound on the 64-agent paper100 sets.

Every episode runs through ``run_episode`` with ``--method lacam`` and its trajectory is checked
with :func:`llmdr.validate_trajectory`. Prints one row per set: solved / unsolvable / timeout
counts, the search time (mean, median, max; the first solution when ``--refine 0``), and the
mean EL and LB over the solved instances.

    python benchmarks/lacam_speed.py --limit 20
    python benchmarks/lacam_speed.py --sets paper100/warehouse_64agents --time 2 --refine 1
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import dataclass, field

from llmdr import RunConfig, load_instance_set, run_episode, validate_trajectory

SETS = ("paper100/warehouse_64agents", "paper100/den312d_64agents", "paper100/random32_64agents",
        "paper100/random64_64agents")


@dataclass
class SetStats:
    """What LaCAM did on one set."""

    name: str
    status: dict[str, int] = field(default_factory=lambda: {"solved": 0, "unsolvable": 0, "timeout": 0})
    seconds: list[float] = field(default_factory=list)
    el: list[int] = field(default_factory=list)
    lb: list[int] = field(default_factory=list)
    refined: int = 0

    def row(self) -> str:
        s, el, lb = self.seconds, self.el, self.lb
        mean_el = f"{statistics.mean(el):7.1f}" if el else "      -"
        mean_lb = f"{statistics.mean(lb):7.1f}" if lb else "      -"
        return (f"{self.name:<30} {self.status['solved']:>6} {self.status['unsolvable']:>6} {self.status['timeout']:>7} "
                f"{statistics.mean(s):7.3f} {statistics.median(s):7.3f} {max(s):7.3f} {mean_el} {mean_lb} {self.refined:>7}")


HEADER = (f"{'set':<30} {'solved':>6} {'unsolv':>6} {'timeout':>7} {'mean_s':>7} {'med_s':>7} {'max_s':>7} "
          f"{'EL':>7} {'LB':>7} {'refined':>7}")


def measure_set(spec: str, method: str, limit: int | None) -> SetStats:
    """Run ``method`` on the first ``limit`` instances of ``spec``, validating every trajectory."""
    inst_set = load_instance_set(spec)
    stats = SetStats(spec.rsplit("/", 1)[-1])
    for inst in inst_set.instances[:limit]:
        episode = run_episode(inst, RunConfig(method))
        validate_trajectory(episode.trajectory.to_dict())
        info = episode.result.extra["lacam"]
        stats.status[info["status"]] += 1
        stats.seconds.append(info["seconds"])
        stats.refined += bool(info["refined"])
        if episode.result.success:
            stats.el.append(episode.result.steps)
            stats.lb.append(episode.result.lower_bound)
    return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", default=list(SETS))
    parser.add_argument("--limit", type=int, default=None, help="first N instances of each set (default: all)")
    parser.add_argument("--time", type=float, default=5.0, help="seconds for the first solution")
    parser.add_argument("--refine", type=float, default=0.0, help="seconds of LaCAM* refinement")
    args = parser.parse_args()
    method = f"lacam:time={args.time:g},refine={args.refine:g}"
    print(f"method {method}; EL and LB over the solved instances")
    print(HEADER)
    for spec in args.sets:
        print(measure_set(spec, method, args.limit).row(), flush=True)


if __name__ == "__main__":
    main()
