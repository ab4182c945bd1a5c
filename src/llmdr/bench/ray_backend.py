"""The Ray backend (optional extra ``llmdr[ray]``): the same tasks as the process pool, on a cluster.

``address="local"`` starts a private local Ray instance with ``workers`` CPUs and shuts it
down afterwards; ``"auto"`` or ``"HOST:PORT"`` joins a running cluster. Workers run
:func:`llmdr.bench.tasks.run_task`, so llmdr must be installed on every node.

What travels to a worker is each :class:`~llmdr.bench.tasks.Task` (pickled: the set's path
and, for a generated set, its spec; the :class:`~llmdr.results.RunConfig`; the columns);
the worker builds the policy and detector from their specs and sends back the rows, which
only the driver writes. Instance-set files (``paper100/...``, paths) must be readable at
the same path on every node (a shared file system); a generated set (``generate:``, e.g.
the ``scale`` config) needs nothing: a node that cannot see the driver's cached file draws
the same seeded instances itself. Only built-in and entry-point policy and detector kinds,
and files (checkpoints, ``python:`` modules) present on the node, exist on remote workers.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from typing import Any

from llmdr.bench.tasks import Task, run_task

IN_FLIGHT_PER_CPU = 4


def import_ray() -> Any:
    """The ``ray`` module, or an ``ImportError`` that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ImportError("the Ray backend needs Ray: pip install 'llmdr[ray]'") from None
    return ray


def run_ray(tasks: Sequence[Task], address: str, workers: int) -> Iterator[list[dict[str, Any]]]:
    """Each task's rows as it finishes on Ray (at most ``IN_FLIGHT_PER_CPU`` per CPU queued)."""
    ray = import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        cpus = int(ray.cluster_resources().get("CPU", workers))
        todo = iter(tasks)
        running = [remote.remote(t) for t in itertools.islice(todo, IN_FLIGHT_PER_CPU * max(cpus, 1))]
        while running:
            finished, running = ray.wait(running, num_returns=1)
            yield ray.get(finished[0])
            nxt = next(todo, None)
            if nxt is not None:
                running.append(remote.remote(nxt))
    finally:
        if started_here:
            ray.shutdown()
