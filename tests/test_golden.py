"""Behaviour unchanged: a fixed-seed race and tournament give the results recorded in tests/data.

A refactor must pass this untouched. After an intended change of behaviour, record the files
again with ``python scripts/record_golden.py`` and commit them with the change (their diff says
what changed). Floats are compared to 1e-9 relative: the same code on the same machine gives the
same bits, and a round-off change elsewhere (a BLAS kernel) should not fail the suite.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from golden import GOLDEN_DIR, golden_race, golden_tournament


def _diff(a: Any, b: Any, where: str = "") -> list[str]:
    """Where ``a`` and ``b`` differ (floats to 1e-9 relative), as readable paths."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}: keys {sorted(set(a) ^ set(b))}"] if set(a) != set(b) else []
        for k in sorted(set(a) & set(b)):
            out += _diff(a[k], b[k], f"{where}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items, recorded {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff(x, y, f"{where}[{i}]")]
    if isinstance(a, float) and isinstance(b, float | int) and not isinstance(b, bool):
        return [] if math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12) else [f"{where}: {a!r} != recorded {b!r}"]
    return [] if a == b else [f"{where}: {a!r} != recorded {b!r}"]


@pytest.mark.parametrize("name", ["race", "tournament"])
def test_results_match_the_recorded_ones(name: str, tmp_path) -> None:
    recorded = json.loads((GOLDEN_DIR / f"golden_{name}.json").read_text())
    result = golden_race() if name == "race" else golden_tournament(tmp_path / "t")
    result = json.loads(json.dumps(result))  # the same types as the recorded JSON
    diffs = _diff(result, recorded)
    assert not diffs, "results changed (record again if intended):\n" + "\n".join(diffs[:20])


def test_the_comparison_sees_a_change() -> None:
    recorded = json.loads((GOLDEN_DIR / "golden_race.json").read_text())
    changed = json.loads(json.dumps(recorded))
    changed["cars"][0]["wall_collisions"] += 1
    changed["cars"][1]["total_time_s"] = (changed["cars"][1]["total_time_s"] or 0.0) + 1e-6
    diffs = _diff(changed, recorded)
    assert len(diffs) == 2 and "wall_collisions" in diffs[0]
