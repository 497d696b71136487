"""The fixed-seed race and tournament whose results must not change under a refactor.

Used by ``tests/test_golden.py`` and recorded by ``scripts/record_golden.py``. Small on purpose
(the oval, one lap): the classical stack with its planner in one race, a shipped PPO policy
against pure pursuit in a two-race tournament.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

GOLDEN_DIR = Path(__file__).parent / "data"


def golden_race() -> dict[str, Any]:
    from mjrace.eval.race_runner import RaceSetup, run_race

    return run_race(RaceSetup(track="oval", agents=("mcts-lqr", "lqr"), laps=1, seed=3), progress=False)


def golden_tournament(tmp: Path) -> dict[str, Any]:
    from mjrace.eval.tournament import TournamentConfig, run_tournament

    shutil.rmtree(tmp, ignore_errors=True)
    cfg = TournamentConfig(agents=("ours", "pure-pursuit"), tracks=("oval",), races_per_pair=2, laps=1)
    run_tournament(cfg, tmp, progress=False)
    races = sorted((json.loads(line) for line in (tmp / "races.jsonl").read_text().splitlines()),
                   key=lambda r: r["id"])
    summary = json.loads((tmp / "summary.json").read_text())
    shutil.rmtree(tmp, ignore_errors=True)
    return {"races": races, "summary": summary}
