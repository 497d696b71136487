"""`mjrace sweep` on the local backend: one run per (method, seed), resumable, settings checked,
then checkpoint selection and a tournament of the chosen policies. (On Ray: tests/test_ray.py.)"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from helpers import TINY_SWEEP, set_args

from mjrace.cli import main
from mjrace.errors import ConfigError
from mjrace.train.sweep import SweepConfig, run_cpus, run_name, run_status

SWEEP = ["sweep", "--methods", "ours", "--seeds", "0,1", "--steps", "128", *set_args(TINY_SWEEP),
         "--workers", "1", "--no-progress"]


def _latest(run: Path) -> dict:
    return json.loads((run / "checkpoints" / "latest.json").read_text())


def _cut_back_to_64(run: Path) -> None:
    """Leave ``run`` as a kill after its first checkpoint leaves it: latest.json at 64 steps."""
    state = _latest(run)
    state.update(steps=64, last_checkpoint=64, model="ckpt_000000064.zip", vecnorm="ckpt_000000064.vecnorm.pkl",
                 snapshots=[s for s in state["snapshots"] if int(Path(s).stem.split("_")[1]) <= 64])
    (run / "checkpoints" / "latest.json").write_text(json.dumps(state))


def test_sweep_trains_each_seed_and_resumes_only_unfinished_runs(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main([*SWEEP, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(capsys.readouterr().out) == summary
    assert sorted(summary["runs"]) == ["ours-seed0", "ours-seed1"] and summary["failed_runs"] == []
    for seed in (0, 1):
        run = out / f"ours-seed{seed}"
        assert summary["runs"][run.name] | {"status": "done", "steps": 128} == summary["runs"][run.name]
        assert run_status(run) == ("done", 128)
        assert yaml.safe_load((run / "config.yaml").read_text())["training"]["seed"] == seed
    assert (out / "ours-seed0" / "policy.zip").read_bytes() != (out / "ours-seed1" / "policy.zip").read_bytes()

    # again without --resume: refused; with other steps: refused
    assert main([*SWEEP, "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*SWEEP, "--out", str(out), "--resume", "--steps", "256"]) == 2
    assert "other settings" in capsys.readouterr().err

    # a run killed after its first checkpoint continues from it; the finished one is left alone
    _cut_back_to_64(out / "ours-seed1")
    finished = (out / "ours-seed0" / "checkpoints" / "latest.json").stat().st_mtime_ns
    assert main([*SWEEP, "--out", str(out), "--resume"]) == 0
    capsys.readouterr()
    assert run_status(out / "ours-seed1") == ("done", 128)
    steps = [int(r.split(",")[0]) for r in (out / "ours-seed1" / "curves.csv").read_text().splitlines()[1:]]
    assert steps == [64, 128]
    assert (out / "ours-seed0" / "checkpoints" / "latest.json").stat().st_mtime_ns == finished


@pytest.mark.parametrize("args, message", [
    (["--methods", "nosuch"], "unknown method"),
    (["--set", "training.seed=3"], "training.seed"),
    (["--set", "ppo.nope=1"], "ppo.nope"),
    (["--seeds", "1,1"], "seeds repeat"),
    (["--steps", "0"], "steps must be >= 1"),
    (["--backend", "ray", "--workers", "2"], "--workers sets"),
    (["--address", "127.0.0.1:6379"], "--backend ray"),
    (["--tournament", "--tournament-agents", "nosuchagent"], "unknown agent"),
    (["--select", "--select-tracks", "test-0"], "leak the test set"),
    (["--resume"], "no sweep to resume"),
])
def test_sweep_bad_input_exits_2(args, message, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main([*SWEEP, "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mjrace: error: ") and message in err and "Traceback" not in err
    assert not (out / "ours-seed0").exists()


def test_sweep_config_runs_and_resources():
    from mjrace.train.config import load_method_config

    cfg = SweepConfig(methods=("ours", "e2e"), seeds=(0, 2))
    assert cfg.runs() == [("ours-seed0", "ours", 0), ("ours-seed2", "ours", 2), ("e2e-seed0", "e2e", 0),
                          ("e2e-seed2", "e2e", 2)]
    assert run_name("configs/mine.yaml", 3) == "mine-seed3"
    assert run_cpus(load_method_config("ours", {"training.vec_env": "subproc"})) == 16.0  # one per env
    assert run_cpus(load_method_config("ours", {"training.workers": 3})) == 3.0  # batched: one per worker
    assert run_cpus(load_method_config("ours", {"training.workers": 40})) == 16.0  # at most one per env
    assert run_cpus(load_method_config("ours", {"training.vec_env": "dummy"})) == 1.0
    with pytest.raises(ConfigError, match="same run names"):
        SweepConfig(methods=("ours", "a/ours.yaml"))


@pytest.mark.slow
def test_sweep_selects_checkpoints_and_races_the_chosen_policies(tmp_path, capsys):
    """--select chooses each run's checkpoint on validation races; --tournament races the
    chosen policies (named by run) against a further agent, in processes side by side."""
    out = tmp_path / "sweep"
    args = ["sweep", "--methods", "ours", "--seeds", "0,1", "--steps", "128", *set_args(TINY_SWEEP),
            "--out", str(out), "--no-progress", "--workers", "2", "--laps", "1",
            "--select", "--select-tracks", "oval", "--select-opponent", "pure-pursuit", "--select-races", "1",
            "--tournament", "--tournament-agents", "pure-pursuit", "--tournament-tracks", "oval",
            "--tournament-races", "2"]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    for name, row in summary["runs"].items():
        sel = json.loads((out / name / "selection" / "summary.json").read_text())
        assert row["chosen"] == sel["policy"] and row["chosen_steps"] == sel["best"]["steps"]
    t = json.loads((out / "tournament" / "summary.json").read_text())
    assert set(t["agents"]) == {"ours-seed0", "ours-seed1", "pure-pursuit"} and t["n_races"] == 3 * 2
    assert summary["tournament"]["win_rate"] == {a: r["win_rate"] for a, r in t["agents"].items()}
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0  # nothing left to do: the same summary
    assert json.loads((out / "summary.json").read_text()) == summary
    # The same policies by method pairs, into a folder of its own: one pair, its four races (two
    # starts, both sides each) through both seeds of ours.
    assert main([*args, "--resume", "--tournament-pairs", "methods", "--tournament-races", "4",
                 "--tournament-out", "by-method"]) == 0
    t = json.loads((out / "by-method" / "summary.json").read_text())
    assert t["n_races"] == 4 and {a: r["races"] for a, r in t["agents"].items()} == {
        "ours-seed0": 2, "ours-seed1": 2, "pure-pursuit": 4}
