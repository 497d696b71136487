"""Run independent jobs (races, candidates) in worker processes, results as each one ends.

Races are independent and seeded, so a tournament or a checkpoint selection spreads them over
processes without changing any result. Workers are *spawned*, not forked: a fork would copy the
parent's MuJoCo callback, torch threads and any GL context. With ``workers == 1`` (or one job)
everything runs in this process, in order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

T = TypeVar("T")


def run_jobs(fn: Callable[..., T], jobs: Sequence[tuple[Any, ...]], workers: int = 1) -> Iterator[tuple[int, T]]:
    """Yield ``(index, fn(*jobs[index]))`` as each job ends.

    ``fn`` must be a module-level function (it is pickled by name). An exception in a job is
    raised here, and the jobs not yet started are cancelled; so is a KeyboardInterrupt.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1 or len(jobs) <= 1:
        for i, args in enumerate(jobs):
            yield i, fn(*args)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx)
    try:
        futures = {ex.submit(fn, *args): i for i, args in enumerate(jobs)}
        for f in as_completed(futures):
            yield futures[f], f.result()
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
