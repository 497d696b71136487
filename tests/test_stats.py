"""Table I with confidence intervals (mjrace.eval.stats) and the seed bands of the training
figures (mjrace.train.plots), through the Python API and ``mjrace stats``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mjrace.cli import main
from mjrace.errors import ConfigError
from mjrace.eval.stats import BootstrapConfig, bootstrap, method_win_matrix, split_agent, table_one
from mjrace.train.plots import seed_band


def _car(agent: str, lap: float | None, wall: int = 0, behind: int = 0, dist: float = 1.0) -> dict:
    return {"agent": agent, "mean_lap_s": lap, "wall_collisions": wall,
            "opponent_collisions_from_behind": behind, "mean_raceline_distance_m": dist,
            "illegal_lane_changes": 0}


def _race(i: int, a: dict, b: dict, winner: str | None) -> dict:
    return {"id": f"t|{a['agent']}|{b['agent']}|{i}", "track": "t", "winner": winner, "cars": [a, b]}


def _records() -> list[dict]:
    """ours (seeds 0, 1) against mcts-lqr: seed 0 wins every race, seed 1 none; one race between
    the two ours seeds that must not count."""
    recs = []
    for i in range(10):
        recs.append(_race(i, _car("ours-seed0", 10.0, wall=1), _car("mcts-lqr", 12.0), "ours-seed0"))
        recs.append(_race(i, _car("mcts-lqr", 12.0), _car("ours-seed1", 14.0, wall=3), "mcts-lqr"))
    recs.append(_race(99, _car("ours-seed0", 1.0, wall=50), _car("ours-seed1", 1.0, wall=50), "ours-seed0"))
    return recs


def test_split_agent():
    assert split_agent("ours-seed2") == ("ours", 2)
    assert split_agent("ours-no-cbf-seed10") == ("ours-no-cbf", 10)
    assert split_agent("mcts-lqr") == ("mcts-lqr", None)


def test_bootstrap_interval_covers_the_seeds_not_only_the_races():
    cfg = BootstrapConfig(n_resamples=500, seed=1)
    const = bootstrap([[2.0] * 20, [2.0] * 20], cfg)
    assert const["mean"] == const["lo"] == const["hi"] == 2.0
    two_seeds = bootstrap([[0.0] * 20, [1.0] * 20], cfg)
    pooled = bootstrap([[0.0] * 20 + [1.0] * 20], cfg)
    assert two_seeds["mean"] == pooled["mean"] == 0.5
    # the seeds disagree completely: drawing seeds spans (nearly) the whole range, races alone not
    assert two_seeds["hi"] - two_seeds["lo"] > 0.9
    assert pooled["hi"] - pooled["lo"] < 0.45
    assert bootstrap([[], []], cfg)["mean"] is None
    assert bootstrap([[1.0, 2.0]], cfg) == bootstrap([[1.0, 2.0]], cfg)  # seeded
    with pytest.raises(ConfigError, match="finite"):
        bootstrap([[1.0, float("nan")]], cfg)
    with pytest.raises(ConfigError, match="level"):
        BootstrapConfig(level=1.5)


def test_table_one_folds_seeds_and_leaves_out_same_method_races():
    table = table_one(_records(), BootstrapConfig(n_resamples=400))
    ours, mcts = table["methods"]["ours"], table["methods"]["mcts-lqr"]
    assert table["excluded_same_method_races"] == 1
    assert ours["seeds"] == [0, 1] and ours["races"] == 20 and mcts["races"] == 20
    assert ours["win_rate"]["mean"] == pytest.approx(0.5) and mcts["win_rate"]["mean"] == pytest.approx(0.5)
    assert ours["mean_lap_time_s"]["mean"] == pytest.approx(12.0)
    assert ours["wall_collisions"]["mean"] == pytest.approx(2.0)  # the 50-wall race is not counted
    # ours' seeds disagree: its interval spans them; mcts-lqr, one agent, lapped 12.0 every race
    assert ours["win_rate"]["lo"] < 0.1 and ours["win_rate"]["hi"] > 0.9
    assert mcts["mean_lap_time_s"]["lo"] == mcts["mean_lap_time_s"]["hi"] == 12.0
    matrix = method_win_matrix(_records(), BootstrapConfig(n_resamples=200))
    assert matrix["wins"]["ours"]["mcts-lqr"] == 10 and matrix["wins"]["mcts-lqr"]["ours"] == 10
    assert matrix["pair_win_rate"]["ours|mcts-lqr"]["mean"] == pytest.approx(0.5)


def test_stats_table_cli(tmp_path: Path, capsys):
    folder = tmp_path / "tournament"
    folder.mkdir()
    (folder / "races.jsonl").write_text("".join(json.dumps(r) + "\n" for r in _records()))
    out = tmp_path / "table"
    assert main(["stats", "table", str(folder), "--out", str(out), "--resamples", "200",
                 "--methods", "ours,mcts-lqr"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[2].startswith("| ours | 0,1 | 20 | 0.50 [")
    saved = json.loads((out / "table1.json").read_text())
    assert saved["n_records"] == 21 and list(saved["methods"]) == ["ours", "mcts-lqr"]
    assert (out / "table1.md").read_text() == text
    assert (out / "win_matrix_methods.png").stat().st_size > 1000
    assert main(["stats", "table", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err


def _write_run(folder: Path, steps: list[int], returns: list[float], wins: list[int]) -> None:
    folder.mkdir(parents=True)
    lines = ["steps,episodes,ep_return,laps"] + [f"{s},2,{r},1.0" for s, r in zip(steps, returns)]
    (folder / "curves.csv").write_text("\n".join(lines) + "\n")
    ev = ["steps,win,ego_laps"] + [f"{s},{w},3" for s in (250000, 500000) for w in wins]
    (folder / "evaluation.csv").write_text("\n".join(ev) + "\n")
    (folder / "run.json").write_text(json.dumps({"total_steps": 1_000_000}))
    (folder / "config.yaml").write_text("curriculum: {enabled: true, t_start_frac: 0.25, t_end_frac: 0.75}\n")


def test_seed_bands_and_the_curves_cli(tmp_path: Path):
    sweep = tmp_path / "sweep"
    steps = list(range(10_000, 200_001, 10_000))
    _write_run(sweep / "ours-seed0", steps, [10.0] * len(steps), [1, 1])
    _write_run(sweep / "ours-seed1", steps[:15], [30.0] * 15, [0, 0])  # a run that stopped early
    band = seed_band([sweep / "ours-seed0", sweep / "ours-seed1"], step=50_000)
    assert band["n_seeds"] == [2]
    assert band["steps"] == [50_000.0, 100_000.0, 150_000.0]  # the windows both seeds reached
    assert np.allclose(band["mean"], 20.0) and np.allclose(band["lo"], 10.0) and np.allclose(band["hi"], 30.0)
    out = tmp_path / "fig"
    assert main(["stats", "curves", str(sweep), "--out", str(out), "--step", "50000"]) == 0
    saved = json.loads((out / "curves.json").read_text())
    assert saved["marks"] == {"t_start": 250000.0, "t_end": 750000.0}
    assert saved["methods"]["ours"]["ep_return"]["mean"][0] == pytest.approx(20.0)
    assert (out / "fig3a_training_reward.png").stat().st_size > 1000
    assert (out / "fig3b_wins.png").stat().st_size > 1000
    assert main(["stats", "curves", str(sweep), "--out", str(out), "--methods", "e2e"]) == 2
