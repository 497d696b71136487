"""Job functions of the Ray backend tests: module-level, so that Ray workers (which get the test
process's ``sys.path``) import them by name. Each one that kills its worker process does so with
``os._exit``: to Ray, a worker lost in the middle of its task."""

from __future__ import annotations

import os
from pathlib import Path


def _attempt(log: str) -> int:
    """Append one line to ``log`` and return how many attempts (lines) it now holds."""
    with open(log, "a") as f:
        f.write(f"{os.getpid()}\n")
    return len(Path(log).read_text().splitlines())


def register_dying_lqr(log: str | None, after_steps: int = 50) -> None:
    """Register ``dying-lqr``: the LQR agent, whose process exits after ``after_steps`` actions
    of the first attempt recorded in ``log`` (``None``: never)."""
    from mjrace.agents import make_agent, register_agent

    class Dying:
        name = "dying-lqr"

        def __init__(self) -> None:
            self.inner = make_agent("lqr")
            self.steps = 0

        def reset(self, ctx, seed=None):
            return self.inner.reset(ctx, seed=seed)

        def act(self, ob):
            self.steps += 1
            if log is not None and self.steps == after_steps and len(Path(log).read_text().splitlines()) == 1:
                os._exit(1)
            return self.inner.act(ob)

    register_agent("dying-lqr", "the LQR agent, killing its process mid-race on a first attempt")(
        lambda **_: Dying())


def race_dying_first_attempt(log: str, setup):
    """A race whose worker dies mid-race on the first attempt and races through on the next."""
    from mjrace.eval.race_runner import run_race

    _attempt(log)
    register_dying_lqr(log)
    return run_race(setup, progress=False)


def always_dies(log: str) -> None:
    _attempt(log)
    os._exit(1)


def read_shipped(ref) -> bytes:
    return Path(ref.local_path()).read_bytes()


def race_unless_seed_1(setup, files=None):
    """:func:`mjrace.eval.tournament._race`, except that the worker of the race with seed 1 dies."""
    from mjrace.eval import tournament

    if setup.seed == 1:
        os._exit(1)
    return tournament._race(setup, files)


def rendezvous(folder: str, me: str, other: str, timeout_s: float) -> bool:
    """Mark ``me`` as running and wait up to ``timeout_s`` for ``other`` to be running too:
    whether the two jobs ran side by side."""
    import time

    Path(folder, me).touch()
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if Path(folder, other).exists():
            return True
        time.sleep(0.02)
    return False
