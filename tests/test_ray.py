"""The Ray backend on a local Ray (2 CPUs, one for the whole module): tournaments equal to the local
backend's, workers killed mid-race retried or reported, shipped policy files, sweeps that resume
after a killed run; and mjrace without Ray installed."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
import ray_jobs
from helpers import TINY_SWEEP

from mjrace.cli import main
from mjrace.errors import MjraceError
from mjrace.eval import race_runner, tournament
from mjrace.eval.backends import JobFailure, LocalBackend, RayBackend, Resources
from mjrace.eval.race_runner import RaceSetup, run_race
from mjrace.eval.tournament import TournamentConfig, run_tournament

# One xdist worker runs every test of this module, so that they share one Ray.
pytestmark = pytest.mark.xdist_group("ray")

TOUR = ["--tracks", "oval", "--races", "2", "--laps", "1", "--no-progress"]


@pytest.fixture(scope="module")
def ray_local():
    import ray

    # the workers import mjrace from this checkout and the job functions of tests/ray_jobs.py
    here = Path(__file__).resolve().parent
    path = os.pathsep.join([str(here.parent), str(here), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
             runtime_env={"env_vars": {"PYTHONPATH": path}})
    try:
        yield ray
    finally:
        ray.shutdown()


def _policy_copy(tmp_path: Path) -> Path:
    from mjrace.agents.policy import POLICY_DIR

    pol = tmp_path / "mine.zip"
    shutil.copyfile(POLICY_DIR / "e2e.zip", pol)
    return pol


def test_tournament_on_ray_equals_the_local_one(ray_local, tmp_path, capsys):
    """Same races, same records, the same summary.json to the byte; a policy file agent is
    shipped to the workers through the object store and keeps its name in the records."""
    pol = _policy_copy(tmp_path)
    agents = ["--agents", f"lqr,{pol}"]
    assert main(["tournament", *agents, *TOUR, "--out", str(tmp_path / "local")]) == 0
    assert main(["tournament", *agents, *TOUR, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    capsys.readouterr()
    local, on_ray = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("local", "ray"))
    assert local["n_races"] == 2 and local["failed_races"] == []
    assert (tmp_path / "ray" / "summary.json").read_bytes() == (tmp_path / "local" / "summary.json").read_bytes()
    assert (race_runner.read_race_log(tmp_path / "ray" / "races.jsonl")
            == race_runner.read_race_log(tmp_path / "local" / "races.jsonl"))
    assert set(on_ray["agents"]) == {"lqr", str(pol)}
    digest = hashlib.sha256(pol.read_bytes()).hexdigest()
    assert (Path(tempfile.gettempdir()) / "mjrace-shipped" / digest / "mine.zip").read_bytes() == pol.read_bytes()


def test_a_worker_killed_mid_race_is_retried(ray_local, tmp_path):
    """The worker exits 50 steps into the race on its first attempt; Ray starts the race again
    in a new worker, and the result is the race's own."""
    log = tmp_path / "attempts"
    setup = RaceSetup(track="oval", agents=("dying-lqr", "pure-pursuit"), laps=1, seed=3)
    [(i, result)] = list(RayBackend(max_retries=2).run(ray_jobs.race_dying_first_attempt, [(str(log), setup)]))
    pids = log.read_text().split()
    assert i == 0 and len(pids) == 2 and pids[0] != pids[1]
    ray_jobs.register_dying_lqr(None)  # the same agent, here, never dying
    assert result == run_race(setup, progress=False)
    assert result["cars"][0]["laps_completed"] == 1


def test_a_job_lost_on_every_attempt_is_reported_and_job_errors_are_raised(ray_local, tmp_path):
    log = tmp_path / "attempts"
    [(i, failure)] = list(RayBackend(max_retries=1).run(ray_jobs.always_dies, [(str(log),)]))
    assert isinstance(failure, JobFailure) and (i, failure.index, failure.attempts) == (0, 0, 2)
    assert len(log.read_text().split()) == 2 and "Worker" in failure.error
    # an exception of the job itself: not retried, raised as itself (one clean line in the CLI)
    with pytest.raises(MjraceError, match="nosuchtrack") as err:
        list(RayBackend().run(tournament._race, [(RaceSetup(track="nosuchtrack"),)]))
    assert type(err.value).__module__.startswith("mjrace")


def test_a_dead_local_worker_is_one_clean_error(tmp_path):
    """The local pool cannot retry (it cannot tell whose job killed it): one MjraceError."""
    log = tmp_path / "attempts"
    with pytest.raises(MjraceError, match="worker process died"):
        list(LocalBackend(2).run(ray_jobs.always_dies, [(str(log),), (str(log),)]))


def test_shipped_files_do_not_need_the_drivers_path(ray_local, tmp_path):
    p = tmp_path / "policy.zip"
    p.write_bytes(os.urandom(1000))
    data = p.read_bytes()
    backend = RayBackend()
    ref = backend.ship(p)
    p.unlink()  # only the object store has it now
    assert [r for _, r in backend.run(ray_jobs.read_shipped, [(ref,)], Resources(cpus=0.5))] == [data]
    assert LocalBackend().ship(tmp_path / "x.zip").local_path() == str(tmp_path / "x.zip")


def test_jobs_declare_their_cpus(ray_local, tmp_path):
    """On 2 CPUs, jobs of 2 CPUs each run one at a time, jobs of 1 CPU two at a time."""
    backend = RayBackend()

    def side_by_side(cpus: float, timeout_s: float) -> list[bool]:
        d = tmp_path / str(cpus)
        d.mkdir()
        jobs = [(str(d), "a", "b", timeout_s), (str(d), "b", "a", timeout_s)]
        return [seen for _, seen in sorted(backend.run(ray_jobs.rendezvous, jobs, [Resources(cpus=cpus)] * 2))]

    assert side_by_side(1.0, 60.0) == [True, True]
    assert sorted(side_by_side(2.0, 2.0)) == [False, True]  # the first waited in vain; the second found its mark


class _LosingSeed1(RayBackend):
    """Runs a tournament's races with the worker of every seed-1 race dying."""

    def run(self, fn, jobs, resources=None):
        assert fn is tournament._race
        return super().run(ray_jobs.race_unless_seed_1, jobs, resources)


def test_tournament_reports_a_lost_race_and_a_resume_races_it(ray_local, tmp_path):
    cfg = TournamentConfig(agents=("lqr", "pure-pursuit"), tracks=("oval",), races_per_pair=2, laps=1)
    s = run_tournament(cfg, tmp_path, progress=False, backend=_LosingSeed1(max_retries=0))
    assert [f["id"] for f in s["failed_races"]] == ["oval|lqr|pure-pursuit|1"]
    assert s["n_races"] == 1 and len((tmp_path / "races.jsonl").read_text().splitlines()) == 1
    assert "Failed races (1;" in (tmp_path / "summary.md").read_text()
    s = run_tournament(cfg, tmp_path, progress=False, backend=RayBackend())
    assert s["n_races"] == 2 and s["failed_races"] == []
    assert set(race_runner.read_race_log(tmp_path / "races.jsonl")) == {r["id"] for r in tournament.schedule(cfg)}


def _kill_after_first_checkpoint(run: Path, killed: list, timeout_s: float = 180.0) -> None:
    """SIGKILL the worker training ``run`` once its first checkpoint is complete."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            steps = json.loads((run / "checkpoints" / "latest.json").read_text())["steps"]
            pid = json.loads((run / "worker.json").read_text())["pid"]
        except (OSError, ValueError, KeyError):
            time.sleep(0.01)
            continue
        if steps >= 64 and pid not in killed:
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
            return
        time.sleep(0.01)


def _curve_steps(run: Path) -> list[int]:
    return [int(line.split(",")[0]) for line in (run / "curves.csv").read_text().splitlines()[1:]]


def test_sweep_on_ray_finishes_and_resumes_after_a_run_is_killed(ray_local, tmp_path):
    """Two tiny runs side by side (1 CPU each); the worker of one is killed after its first
    checkpoint: it is reported, the other finishes; --resume continues it from its checkpoint
    and leaves the finished one alone."""
    from mjrace.train.sweep import SweepConfig, run_status, run_sweep

    # 8 rollouts: the kill after the first checkpoint has 7 rollouts' time (about 2 s) to land
    cfg = SweepConfig(methods=("ours",), seeds=(0, 1), steps=512, overrides=TINY_SWEEP)
    out = tmp_path / "sweep"
    victim, other = out / "ours-seed1", out / "ours-seed0"
    killed: list[int] = []
    watcher = threading.Thread(target=_kill_after_first_checkpoint, args=(victim, killed), daemon=True)
    watcher.start()
    s = run_sweep(cfg, out, backend=RayBackend(max_retries=0), progress=False)
    watcher.join()
    assert len(killed) == 1
    assert [f["id"] for f in s["failed_runs"]] == ["ours-seed1"] and s["runs"]["ours-seed1"]["status"] == "failed"
    assert (s["runs"]["ours-seed0"]["status"], s["runs"]["ours-seed0"]["steps"]) == ("done", 512)
    assert run_status(other) == ("done", 512)
    status, steps = run_status(victim)
    assert status == "partial" and 64 <= steps < 512
    finished = (other / "checkpoints" / "latest.json").stat().st_mtime_ns
    with pytest.raises(MjraceError, match="--resume"):
        run_sweep(cfg, out, backend=RayBackend(), progress=False)
    s = run_sweep(cfg, out, resume=True, backend=RayBackend(max_retries=0), progress=False)
    assert s["failed_runs"] == [] and {r["status"] for r in s["runs"].values()} == {"done"}
    assert run_status(victim) == ("done", 512) and _curve_steps(victim) == list(range(64, 513, 64))
    assert (other / "checkpoints" / "latest.json").stat().st_mtime_ns == finished  # not run again
    assert json.loads((victim / "worker.json").read_text())["pid"] != killed[0]
    assert (victim / "policy.zip").read_bytes() != (other / "policy.zip").read_bytes()  # seeds differ


@pytest.mark.slow
def test_sweep_on_ray_retries_a_killed_run_from_its_checkpoint(ray_local, tmp_path):
    """With retries, a run whose worker is killed is started again by Ray and continues from its
    last checkpoint: the sweep finishes without a resume."""
    from mjrace.train.sweep import SweepConfig, run_status, run_sweep

    cfg = SweepConfig(methods=("ours",), seeds=(5,), steps=512, overrides=TINY_SWEEP)
    run = tmp_path / "ours-seed5"
    killed: list[int] = []
    watcher = threading.Thread(target=_kill_after_first_checkpoint, args=(run, killed), daemon=True)
    watcher.start()
    s = run_sweep(cfg, tmp_path, backend=RayBackend(max_retries=2), progress=False)
    watcher.join()
    assert len(killed) == 1 and s["failed_runs"] == [] and run_status(run) == ("done", 512)
    assert _curve_steps(run) == list(range(64, 513, 64))
    assert json.loads((run / "worker.json").read_text())["pid"] != killed[0]


def test_mjrace_works_without_ray(tmp_path, monkeypatch, capsys):
    """With ray not importable, the local backend runs as before and --backend ray is one clean
    error naming the extra."""
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    args = ["tournament", "--agents", "lqr,pure-pursuit", "--tracks", "oval", "--races", "1", "--laps", "1",
            "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "local")]) == 0
    assert json.loads((tmp_path / "local" / "summary.json").read_text())["n_races"] == 1
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'mjrace[ray]'" in err and "Traceback" not in err


@pytest.mark.slow
def test_selection_and_tournament_of_a_sweep_on_ray_equal_the_local_ones(ray_local, tmp_path, capsys):
    """A finished 1-run sweep, copied twice, then resumed with --select --tournament on each
    backend: the same selection races (the candidates shipped to the workers), the same choice,
    the same tournament records; and `mjrace select-checkpoint --backend ray` agrees."""
    import csv

    from helpers import set_args

    base = ["sweep", "--methods", "ours", "--seeds", "0", "--steps", "128", *set_args(TINY_SWEEP),
            "--no-progress"]
    assert main([*base, "--out", str(tmp_path / "local"), "--workers", "1"]) == 0
    shutil.copytree(tmp_path / "local", tmp_path / "ray")
    more = ["--resume", "--laps", "1", "--select", "--select-tracks", "oval", "--select-opponent", "pure-pursuit",
            "--select-races", "1", "--select-from-frac", "0", "--select-every", "1",
            "--tournament", "--tournament-agents", "pure-pursuit,lqr",
            "--tournament-tracks", "oval", "--tournament-races", "1"]
    assert main([*base, "--out", str(tmp_path / "local"), "--workers", "1", *more]) == 0
    assert main([*base, "--out", str(tmp_path / "ray"), "--backend", "ray", *more]) == 0
    capsys.readouterr()

    def selection(root: Path) -> list[dict]:
        return sorted(csv.DictReader(open(root / "ours-seed0" / "selection" / "races.csv")),
                      key=lambda r: r["candidate"])

    assert selection(tmp_path / "ray") == selection(tmp_path / "local") and len(selection(tmp_path / "local")) == 2
    for f in ("ours-seed0/policy_val_best.zip", "tournament/summary.json"):
        assert (tmp_path / "ray" / f).read_bytes() == (tmp_path / "local" / f).read_bytes()
    assert (race_runner.read_race_log(tmp_path / "ray" / "tournament" / "races.jsonl")
            == race_runner.read_race_log(tmp_path / "local" / "tournament" / "races.jsonl"))
    run = tmp_path / "ray" / "ours-seed0"
    shutil.rmtree(run / "selection")
    assert main(["select-checkpoint", str(run), "--tracks", "oval", "--opponent", "pure-pursuit", "--races", "1",
                 "--laps", "1", "--from-frac", "0", "--every", "1", "--backend", "ray", "--no-progress"]) == 0
    capsys.readouterr()
    assert selection(tmp_path / "ray") == selection(tmp_path / "local")
