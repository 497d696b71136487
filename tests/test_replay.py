"""Recorded World trajectories replay to round-off on the current code.

``tests/data/replay_*.npz`` hold fixed action sequences and the ``qpos``/``qvel`` they produced
(``scripts/record_replay.py``); a change meant to keep the physics identical must pass this
without recording. The files were first recorded before the cars' inputs became MuJoCo
actuators, so this also shows that change kept the physics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
#: Agreement required between the recording and the replay (m, rad, m/s, rad/s).
TOLERANCE = 1e-9


@pytest.mark.parametrize("name", ["oval", "flat"])
def test_replay_matches_recording(load_script, name: str) -> None:
    script = load_script("record_replay")
    rec, got = script.replay(DATA / f"replay_{name}.npz")
    n_cars = len(rec["cars"])
    assert rec["qpos"].shape == (rec["actions"].shape[0] // script.EVERY + 1, 7 * n_cars)
    # the recording is not trivial: every car moved, and the tire scale changed on the way
    moved = np.linalg.norm((rec["qpos"][-1] - rec["qpos"][0]).reshape(n_cars, 7)[:, :2], axis=1)
    assert moved.min() > 0.5 and len(np.unique(rec["t_s"])) == 2
    np.testing.assert_array_equal(got["time"], rec["time"])
    for key in ("qpos", "qvel"):
        err = np.abs(got[key] - rec[key]).max()
        assert err <= TOLERANCE, f"{name}: {key} differs by {err:.3g} from the recording"
