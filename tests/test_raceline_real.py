"""Slow: the racing line on the 4 real tracks of ../shared/tracks vs the database's own line.

Needs the development data in /work/shared/tracks (absent from a fresh clone: then skipped).
Norisring is excluded from the lap-time assertion: the database's line there leaves the track by
1.4 m (measured in bench/raceline.py), so it is not a feasible reference; ours must stay inside.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from mjrace.raceline import GGV, compute_raceline, evaluate_line
from mjrace.tracks.io import read_tum

FOLDER = Path(__file__).resolve().parents[1] / "../shared/tracks"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["Monza", "BrandsHatch", "Norisring", "Spielberg"])
def test_real_track_line(name):
    if not (FOLDER / f"{name}.csv").is_file():
        pytest.skip("development tracks not available (../shared/tracks)")
    ggv = GGV.flat(12.0, 12.0, v_max=100.0)
    t0 = time.perf_counter()
    track = read_tum(FOLDER / f"{name}.csv", validate=False)
    line = compute_raceline(track, width=0.5, ggv=ggv)
    elapsed = time.perf_counter() - t0
    s, e = track.to_frenet(line.path.xy(line.path.sample(0.1)))
    assert np.all(e <= track.width_left(s)) and np.all(e >= -track.width_right(s))
    db = np.loadtxt(FOLDER / f"{name}_raceline.csv", delimiter=",", comments="#")
    ref = evaluate_line(db, ggv, float(line.s[1] - line.s[0]))
    if name != "Norisring":
        assert line.lap_time <= ref.lap_time
    if name == "Monza":
        assert elapsed < 5.0
