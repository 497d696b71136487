"""Record the short World trajectories that ``tests/test_replay.py`` replays.

Each scenario is a World (track or flat ground, cars) driven by a fixed action sequence for
``STEPS`` control steps, with a tire-scale change half way; the script stores the actions, the
tire scale of every step, and ``qpos``/``qvel``/``time`` every ``EVERY`` steps (and at the start)
in ``tests/data/replay_<name>.npz``. The test replays the actions on the current code and asserts
agreement to round-off: a change that is meant to keep the physics identical must pass it
without recording. Run after an *intended* change of the physics::

    python scripts/record_replay.py

and commit ``tests/data/replay_*.npz`` with the change.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mjrace import World
from mjrace.tracks import get_track

DATA_DIR = Path(__file__).resolve().parents[1] / "tests" / "data"

#: Control steps per scenario.
STEPS = 200
#: qpos/qvel are stored every this many control steps.
EVERY = 10
#: The tire scale switches to this value half way through (exercises ``World.set_tire_scale``).
T_S_LATE = 0.5

#: name -> (track or None, cars, start poses ``(x, y, yaw, vx)`` or None for the World's
#: default, seed of the action sequence). The oval run has wall and car-car contacts from the
#: start at rest; the flat run mixes cars (different ``delta_max``), starts them moving, apart,
#: and brakes the last one into reverse.
SCENARIOS: dict[str, tuple[str | None, tuple[str, ...], tuple | None, int]] = {
    "oval": ("oval", ("h2h", "h2h"), None, 1),
    "flat": (None, ("h2h", "orca", "formula"), ((0, 0, 0, 4), (0, -5, 0.5, 1), (0, -15, 0, 10)), 2),
}


def make_actions(n_cars: int, seed: int, steps: int = STEPS) -> np.ndarray:
    """``(steps, n_cars, 2)``: smooth random throttle and steering, some steps beyond [-1, 1]
    (the World clips them) and a braking phase into reverse for the last car."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)[:, None]
    phase = rng.uniform(0.0, 2.0 * np.pi, size=(2, n_cars))
    freq = rng.uniform(0.02, 0.08, size=(2, n_cars))
    throttle = 0.6 + 0.7 * np.sin(freq[0] * t + phase[0])  # reaches 1.3: clipped
    steer = 1.2 * np.sin(freq[1] * t + phase[1])  # reaches 1.2: clipped
    throttle[steps // 2 :, -1] = -1.0  # brake, stop, reverse
    return np.stack([throttle, steer], axis=-1)


def run(
    track: str | None,
    cars: tuple[str, ...],
    poses: np.ndarray | None,
    actions: np.ndarray,
    t_s: np.ndarray,
) -> dict[str, np.ndarray]:
    """Drive a fresh World from ``poses`` with ``actions`` (tire scale ``t_s[k]`` during step
    ``k``); returns ``qpos``, ``qvel``, ``time`` at step 0 and every :data:`EVERY` steps."""
    world = World(get_track(track) if track else None, list(cars), t_s=float(t_s[0]))
    try:
        world.reset(poses=poses)
        qpos, qvel, time = [world.data.qpos.copy()], [world.data.qvel.copy()], [world.time]
        for k, (a, ts) in enumerate(zip(actions, t_s)):
            if ts != world.t_s:
                world.set_tire_scale(float(ts))
            world.step(a)
            if (k + 1) % EVERY == 0:
                qpos.append(world.data.qpos.copy())
                qvel.append(world.data.qvel.copy())
                time.append(world.time)
        assert not world.diverged, world.diverge_reason
    finally:
        world.close()
    return {"qpos": np.array(qpos), "qvel": np.array(qvel), "time": np.array(time)}


def record(name: str) -> dict[str, Any]:
    """The arrays of scenario ``name`` as stored in its ``.npz``."""
    track, cars, poses, seed = SCENARIOS[name]
    actions = make_actions(len(cars), seed)
    t_s = np.where(np.arange(len(actions)) < len(actions) // 2, 1.0, T_S_LATE)
    start = None if poses is None else np.array(poses, dtype=float)
    out: dict[str, Any] = {
        "track": np.array(track or ""), "cars": np.array(cars),
        "poses": np.zeros((0, 4)) if start is None else start, "actions": actions, "t_s": t_s,
    }  # fmt: skip
    out.update(run(track, cars, start, actions, t_s))
    return out


def replay(path: Path) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(recorded, replayed)``: the arrays of ``path`` and :func:`run` of its inputs on the
    current code."""
    with np.load(path) as z:
        rec = {k: z[k] for k in z.files}
    track = str(rec["track"]) or None
    poses = rec["poses"] if rec["poses"].size else None
    cars = tuple(str(c) for c in rec["cars"])
    return rec, run(track, cars, poses, rec["actions"], rec["t_s"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DATA_DIR, help="folder of the replay files")
    ap.add_argument("--only", choices=sorted(SCENARIOS), help="record one scenario")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name in [args.only] if args.only else SCENARIOS:
        path = args.out / f"replay_{name}.npz"
        np.savez_compressed(path, **record(name))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
