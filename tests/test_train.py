"""Training stack: configs, curriculum, tiny runs with checkpoint/resume, policy agents, CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from mjrace.errors import ConfigError, MjraceError, UnknownNameError
from mjrace.train.config import CONFIG_DIR, load_method_config, method_names
from mjrace.train.curriculum import Schedule

# A small, fast run: 2 in-process envs, a tiny net, racing-line targets (no MCTS), 64-step rollouts.
TINY = {
    "training.n_envs": 2, "training.vec_env": "dummy", "training.checkpoint_every": 128,
    "training.snapshot_every": 128, "ppo.n_steps": 64, "ppo.batch_size": 64, "ppo.n_epochs": 2,
    "network.layers": 2, "network.units": 16, "evaluation.every": 0,
    "env.target": {"source": "raceline"},
}


def test_shipped_methods_load() -> None:
    assert {"ours", "ours-no-cbf", "thakkar", "e2e"} <= set(method_names())
    ours = load_method_config("ours")
    assert ours.curriculum.enabled and ours.curriculum.cbf and ours.env["cbf"]["enabled"]
    assert ours.network.layers == 8 and ours.network.units == 128
    th = load_method_config("thakkar")
    assert th.env_config().observation.reference == "centerline"
    assert th.env_config().target.objective == "min_time" and not th.curriculum.enabled
    assert load_method_config("e2e").env_config().target.source == "none"


def test_every_method_config_loads_under_its_own_name() -> None:
    """Each YAML in the configs folder (the methods and the experiments' variants) loads, names
    itself as its file does, and a variant of ``ours`` differs from it in PPO's discount only
    where it says so."""
    for name in method_names():
        assert load_method_config(name).method == name
    ours, shorter = load_method_config("ours"), load_method_config("ours-gamma099")
    assert shorter.ppo.gamma == 0.99 and ours.ppo.gamma == 0.995
    assert dataclasses.replace(shorter.ppo, gamma=ours.ppo.gamma) == ours.ppo
    assert shorter.env == ours.env and shorter.curriculum == ours.curriculum
    squashed = load_method_config("ours-squashed")
    assert squashed.network.squash == "sample" and ours.network.squash == "mean"
    assert dataclasses.replace(squashed.network, squash="mean") == ours.network and squashed.ppo == ours.ppo


def test_unknown_method_lists_valid() -> None:
    with pytest.raises(UnknownNameError, match="ours-no-cbf"):
        load_method_config("nope")


def _write(tmp_path: Path, mutate) -> Path:
    data = yaml.safe_load((CONFIG_DIR / "ours.yaml").read_text())
    mutate(data)
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_missing_key_names_file_and_key(tmp_path: Path) -> None:
    p = _write(tmp_path, lambda d: d["ppo"].pop("n_steps"))
    with pytest.raises(ConfigError, match=r"m\.yaml: missing key 'ppo\.n_steps'"):
        load_method_config(p)


def test_wrong_type_names_file_and_key(tmp_path: Path) -> None:
    p = _write(tmp_path, lambda d: d["training"].__setitem__("n_envs", "sixteen"))
    with pytest.raises(ConfigError, match=r"m\.yaml: key 'training\.n_envs' must be int"):
        load_method_config(p)
    p = _write(tmp_path, lambda d: d["curriculum"].__setitem__("enabled", 1))
    with pytest.raises(ConfigError, match="curriculum.enabled' must be bool"):
        load_method_config(p)


def test_unknown_key_and_bad_env_override(tmp_path: Path) -> None:
    p = _write(tmp_path, lambda d: d["ppo"].__setitem__("learnin_rate", 1.0))
    with pytest.raises(ConfigError, match="unknown key 'ppo.learnin_rate'"):
        load_method_config(p)
    p = _write(tmp_path, lambda d: d["env"].__setitem__("observation", {"reference": "moon"}))
    with pytest.raises(ConfigError, match=r"m\.yaml: key 'env'.*moon"):
        load_method_config(p)


def test_extends_merges_over_a_base_and_checks_it(tmp_path: Path) -> None:
    base = load_method_config("ours")
    child = tmp_path / "child.yaml"
    child.write_text("extends: ours\nmethod: mine\nppo: {learning_rate: 1.0e-4}\n"
                     "env: {race: {laps: 3}}\n")
    cfg = load_method_config(child)
    assert cfg.method == "mine" and cfg.ppo.learning_rate == 1.0e-4
    assert cfg.ppo.n_steps == base.ppo.n_steps  # the rest of the section comes from the base
    race = cfg.env_config().race
    assert race.laps == 3 and race.stall_time_s == base.env_config().race.stall_time_s
    grandchild = tmp_path / "sub" / "g.yaml"
    grandchild.parent.mkdir()
    grandchild.write_text("extends: ../child.yaml\nmethod: g\ntraining: {n_envs: 4}\n")
    g = load_method_config(grandchild)
    assert g.training.n_envs == 4 and g.ppo.learning_rate == 1.0e-4
    cases = {
        "extends: nosuch\nmethod: x\n": "no such method or file",
        "extends: ours\nppo: {n_steps: 8}\n": "must set its own 'method'",
        "extends: 3\nmethod: x\n": "'extends' must name",
        "extends: loop.yaml\nmethod: x\n": "cycle",
        "extends: ours\nmethod: x\nppo: {n_step: 8}\n": "unknown key 'ppo.n_step'",
    }
    for text, message in cases.items():
        p = tmp_path / "loop.yaml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_method_config(p)


def test_shipped_variants_differ_from_ours_only_where_the_paper_says() -> None:
    ours = load_method_config("ours").env_config()
    for name in ("ours-no-cbf", "ours-no-curriculum", "thakkar", "e2e"):
        env = load_method_config(name).env_config()
        assert not env.cbf.enabled and env.race.stall_time_s == 0.0
        assert env.reward == ours.reward and env.lidar == ours.lidar
        assert env.race.laps == ours.race.laps and env.race.max_time_s == ours.race.max_time_s
    base, decay = load_method_config("ours"), load_method_config("ours-lr-decay")
    assert decay.env_config() == ours and decay.curriculum == base.curriculum
    assert decay.ppo.learning_rate_final_frac == 0.1
    assert dataclasses.replace(decay.ppo, learning_rate_final_frac=1.0) == base.ppo


def test_target_kl_variant_and_early_stop(tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    from mjrace.train.trainer import train

    bounded, unbounded = load_method_config("ours"), load_method_config("ours-unbounded")
    assert bounded.ppo.target_kl == 0.02 and unbounded.ppo.target_kl == 0.0
    assert unbounded.env_config() == bounded.env_config() and unbounded.curriculum == bounded.curriculum
    assert dataclasses.replace(unbounded.ppo, target_kl=0.02) == bounded.ppo
    # every shipped method trains with the bound unless it says otherwise
    for name in ("ours-no-cbf", "ours-no-curriculum", "thakkar", "e2e"):
        assert load_method_config(name).ppo.target_kl == 0.02
    with pytest.raises(ConfigError, match="target_kl"):
        load_method_config("ours", {"ppo.target_kl": -0.1})
    # 2 rollouts of 2 minibatches, 2 epochs each: 4 epochs in all; with a bound no update can
    # meet, each rollout's update stops in its first epoch (SB3 counts the stopped one)
    epochs = {}
    for kl in (0.0, 1e-9):
        out = tmp_path / f"kl{kl}"
        train("ours", steps=256, out=out, overrides={**TINY, "ppo.target_kl": kl}, progress=False)
        latest = json.loads((out / "checkpoints" / "latest.json").read_text())
        model = PPO.load(out / "checkpoints" / latest["model"], device="cpu")
        epochs[kl] = model._n_updates
        assert model.target_kl == (kl or None)
    assert epochs == {0.0: 4, 1e-9: 2}


def test_schedule_values() -> None:
    s = Schedule(True, 500_000, 1_500_000)
    assert s(0) == 0.0 and s(500_000) == 0.0
    assert s(1_000_000) == pytest.approx(0.5)
    assert s(1_250_000) == pytest.approx(0.75)
    assert s(1_500_000) == 1.0 and s(3_000_000) == 1.0
    assert Schedule(False, 0, 1)(0) == 1.0
    cfg = load_method_config("ours")
    scaled = Schedule.from_config(cfg.curriculum, 400_000)
    assert (scaled.t_start, scaled.t_end) == (100_000, 300_000)


def test_curriculum_reaches_subprocess_workers() -> None:
    from mjrace.train.trainer import make_vec_env

    cfg = load_method_config("ours", {"training.n_envs": 2, "env.target": {"source": "raceline"}})
    venv = make_vec_env(cfg, t_s=0.0, seed=0)
    try:
        assert venv.env_method("get_curriculum") == [{"tire": 0.0, "cbf": 0.0}] * 2
        venv.env_method("set_curriculum", 0.3, True, True)
        got = venv.env_method("get_curriculum")
        assert [g["tire"] for g in got] == pytest.approx([0.3, 0.3])
        assert [g["cbf"] for g in got] == pytest.approx([0.3, 0.3])
        venv.env_method("set_curriculum", 0.8, True, False)  # tire only
        got = venv.env_method("get_curriculum")
        assert [g["tire"] for g in got] == pytest.approx([0.8, 0.8])
        assert [g["cbf"] for g in got] == pytest.approx([0.3, 0.3])
    finally:
        venv.close()


def test_solo_fraction_gives_lone_car_workers_and_old_runs_still_load(tmp_path: Path) -> None:
    from mjrace.train.trainer import make_vec_env

    cfg = load_method_config("ours", {"training.n_envs": 4, "training.vec_env": "dummy",
                                      "opponents.solo_fraction": 0.5,
                                      "env.target": {"source": "raceline"}})
    venv = make_vec_env(cfg, t_s=1.0, seed=0)
    try:
        cores = [e.core for e in venv.venv.envs]
        assert [c.n_cars for c in cores] == [2, 2, 1, 1]
        obs = venv.reset()
        assert obs.shape == (4, cores[0].obs_dim)
        assert np.all(obs[2:, 5] == 1.0) and np.all(obs[2:, 6] == 0.0)  # "opponent far ahead"
        for _ in range(5):
            obs, _, _, _ = venv.step(np.tile([0.5, 0.0], (4, 1)))
        assert np.all(np.isfinite(obs))
    finally:
        venv.close()
    # a run saved before the key existed (no opponents.solo_fraction) loads with 0
    data = yaml.safe_load((CONFIG_DIR / "ours.yaml").read_text())
    data["opponents"].pop("solo_fraction", None)
    p = tmp_path / "old.yaml"
    p.write_text(yaml.safe_dump(data))
    assert load_method_config(p).opponents.solo_fraction == 0.0
    with pytest.raises(ConfigError, match="solo_fraction"):
        load_method_config("ours", {"opponents.solo_fraction": 1.5})


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from mjrace.train.trainer import train

    out = tmp_path_factory.mktemp("run") / "ours"
    # 1 s episodes, so that the rollouts hold finished episodes (time limit, stall, wall)
    summary = train("ours", steps=256, out=out, overrides={**TINY, "env.race.max_time_s": 1.0}, progress=False)
    return out, summary


def test_tiny_run_writes_everything(tiny_run) -> None:
    out, summary = tiny_run
    assert summary["steps"] == 256
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert latest["steps"] == 256 and (out / "checkpoints" / latest["model"]).exists()
    assert (out / "checkpoints" / latest["vecnorm"]).exists()
    assert (out / "checkpoints" / "ckpt_000000128.zip").exists()
    assert latest["snapshots"], "a self-play snapshot was taken"
    rows = (out / "curves.csv").read_text().splitlines()
    assert rows[0].startswith("steps,") and len(rows) == 1 + 256 // 128
    t_s = [float(r.split(",")[4]) for r in rows[1:]]
    assert t_s == sorted(t_s) and t_s[0] == 0.0  # the curriculum ramps
    import csv

    from mjrace.sim.race import EndReason

    for row in csv.DictReader(open(out / "curves.csv")):  # every episode end has its reason
        assert int(row["episodes"]) > 0
        fracs = [float(row[f"end_{k}"]) for k in EndReason.ALL]
        assert sum(fracs) == pytest.approx(1.0, abs=1e-3) and float(row["end_time_limit"]) > 0
        assert any(row[f"laps_vs_{k}"] != "" for k in ("follower", "agent", "snapshot"))
    assert list((out / "tb").glob("events.out.tfevents.*"))


def test_opponent_kinds() -> None:
    from mjrace.train.callbacks import opponent_kind

    assert [opponent_kind(n) for n in ("follower", "none", "snapshot-2", "lqr", "pure-pursuit")] == [
        "follower", "none", "snapshot", "agent", "agent"]


def test_existing_run_needs_resume(tiny_run) -> None:
    from mjrace.train.trainer import train

    out, _ = tiny_run
    with pytest.raises(MjraceError, match="--resume"):
        train("ours", steps=256, out=out, overrides=dict(TINY), progress=False)


def test_resume_continues_exactly(tiny_run, tmp_path: Path) -> None:
    import shutil

    from stable_baselines3 import PPO

    from mjrace.train.trainer import train

    src, _ = tiny_run
    out = tmp_path / "ours"
    shutil.copytree(src, out)
    model = PPO.load(out / "checkpoints" / "ckpt_000000256.zip")
    obs = np.random.default_rng(0).normal(size=(5, model.observation_space.shape[0])).astype(np.float32)
    before, _ = model.predict(obs, deterministic=True)
    # Same checkpoint loaded twice gives the same actions; resuming continues the step counter.
    again, _ = PPO.load(out / "checkpoints" / "ckpt_000000256.zip").predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, again)
    summary = train("ours", steps=384, out=out, resume=True, overrides=dict(TINY), progress=False)
    assert summary["steps"] == 384
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert latest["steps"] == 384
    steps = [int(r.split(",")[0]) for r in (out / "curves.csv").read_text().splitlines()[1:]]
    assert steps == [128, 256, 384]
    after = PPO.load(out / "checkpoints" / latest["model"])
    assert after.num_timesteps == 384 and after._n_updates > model._n_updates


def test_corrupt_checkpoint_clear_error(tiny_run, tmp_path: Path) -> None:
    import shutil

    from mjrace.agents.policy import CheckpointError
    from mjrace.train.trainer import train

    src, _ = tiny_run
    out = tmp_path / "ours"
    shutil.copytree(src, out)
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    (out / "checkpoints" / latest["model"]).write_bytes(b"not a zip at all")
    with pytest.raises(CheckpointError, match=latest["model"]):
        train("ours", steps=512, out=out, resume=True, overrides=dict(TINY), progress=False)
    (out / "checkpoints" / "latest.json").write_text("{")
    with pytest.raises(CheckpointError, match="latest.json"):
        train("ours", steps=512, out=out, resume=True, overrides=dict(TINY), progress=False)


def test_policy_agent_own_observation(tiny_run) -> None:
    from mjrace.agents.policy import PolicyAgent
    from mjrace.control.agent import AgentContext, AgentObservation
    from mjrace.task.config import make_config
    from mjrace.task.core import RaceCore

    out, _ = tiny_run
    agent = PolicyAgent.from_file(out / "policy.zip", name="ours")
    core = RaceCore(make_config(None, track="test-0", observation={"reference": "centerline"}))
    core.reset(seed=0)
    agent.reset(AgentContext(track=core.track, car=core.car, index=0, raceline=core.raceline,
                             extras={"core": core}))
    states = core.world.car_states()
    for _ in range(20):
        ob = AgentObservation(states=states, index=0, time=core.race.time)
        a = agent.act(ob)
        assert a.shape == (2,) and np.all(np.abs(a) <= 1.0)
        core.step(np.stack([a, [0.0, 0.0]]))
        states = core.world.car_states()
    # The agent sees e1 to the racing line (its method), not the env's centerline e1.
    raw = agent.observer.update(states)[0]
    assert raw[3] != pytest.approx(core.observations[0][3])
    core.close()


def test_squashed_gaussian_policy_trains_and_races_its_median(tmp_path: Path) -> None:
    """network.squash: sample: the Tanh on the sampled action. Its samples are inside the box
    without clipping, the race-time action is tanh(mean) (the samples' median), the policy file
    rebuilds it exactly, and its log-likelihood is the Gaussian's before the Tanh."""
    import torch

    from mjrace.agents.networks import SquashedGaussianPolicy
    from mjrace.agents.policy import _Actor, read_policy_file
    from mjrace.train.trainer import train

    out = tmp_path / "sq"
    train("ours", steps=128, out=out, overrides={**TINY, "network.squash": "sample"}, progress=False)
    from stable_baselines3 import PPO

    model = PPO.load(out / "checkpoints" / "ckpt_000000128.zip", device="cpu")
    assert isinstance(model.policy, SquashedGaussianPolicy)
    meta, state = read_policy_file(out / "policy.zip")
    assert meta["network"]["squash"] == "sample"
    actor = _Actor(meta, state)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, meta["obs_dim"])).astype(np.float32)
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.as_tensor(obs))
        mean = dist.distribution.mean.numpy()
        model.policy.log_std.fill_(1.0)  # wide noise: many samples at the Tanh's flat end
        dist = model.policy.get_distribution(torch.as_tensor(obs))
        samples = np.stack([dist.get_actions().numpy() for _ in range(2000)])
        u = np.arctanh(np.clip(samples[0], -1 + 1e-6, 1 - 1e-6))
        logp = dist.log_prob(torch.as_tensor(samples[0])).numpy()
    det, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(det, np.tanh(mean), atol=1e-6)
    np.testing.assert_allclose(np.stack([actor(o) for o in obs]), det, atol=1e-6)
    assert np.all(np.abs(samples) <= 1.0) and np.abs(samples).max() > 0.99
    # the sample median per observation is the deterministic action (to sampling error)
    assert np.abs(np.median(samples, axis=0) - det).max() < 0.25
    sd = np.exp(1.0)
    gauss = -0.5 * ((u - mean) / sd) ** 2 - np.log(sd) - 0.5 * np.log(2 * np.pi)
    jac = np.log(1 - samples[0] ** 2 + 1e-6)
    inside = np.all(np.abs(samples[0]) < 0.999, axis=1)  # float32's tanh keeps u there
    assert inside.sum() > 32
    np.testing.assert_allclose(logp[inside], (gauss - jac).sum(axis=1)[inside], rtol=1e-3, atol=1e-3)
    with pytest.raises(ConfigError, match="network.squash"):
        load_method_config("ours", {"network.squash": "tanh"})


def test_corrupt_policy_file(tmp_path: Path) -> None:
    from mjrace.agents.policy import CheckpointError, PolicyAgent

    p = tmp_path / "ours.zip"
    p.write_bytes(b"\x00" * 10)
    with pytest.raises(CheckpointError, match="ours.zip"):
        PolicyAgent.from_file(p)
    with pytest.raises(CheckpointError, match="does not exist"):
        PolicyAgent.from_file(tmp_path / "missing.zip")


def test_cli_exits_2_on_bad_input(tmp_path: Path, capsys) -> None:
    from mjrace.cli import main

    assert main(["train", "--method", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "unknown method" in capsys.readouterr().err
    p = _write(tmp_path, lambda d: d["ppo"].__setitem__("gamma", "high"))
    assert main(["train", "--method", str(p), "--out", str(tmp_path / "y")]) == 2
    assert "ppo.gamma" in capsys.readouterr().err
    assert main(["train", "--method", "ours", "--resume", "--out", str(tmp_path / "z")]) == 2
    assert "latest.json" in capsys.readouterr().err
    assert main(["train", "--method", "ours", "--set", "ppo.nope=1", "--out", str(tmp_path / "w")]) == 2


@pytest.mark.parametrize("method", ["ours", "ours-no-cbf", "thakkar", "e2e", "ours-no-curriculum"])
def test_shipped_policy_drives_forward(method: str) -> None:
    """Each shipped policy loads by its agent name, matches its method's observation, and drives:
    from the grid of a held-out test track it makes progress in 3 s of race time."""
    from mjrace.agents import make_agent
    from mjrace.control.agent import AgentContext, AgentObservation
    from mjrace.task.config import make_config
    from mjrace.task.core import RaceCore

    agent = make_agent(method)
    # the checkpoint of a 2M-step run chosen on the validation tracks (from half the run on)
    assert agent.meta["method"] == method and agent.meta["num_timesteps"] >= 1_000_000
    core = RaceCore(make_config(None, track="test-1", n_cars=1))
    core.reset(seed=0)
    agent.reset(AgentContext(track=core.track, car=core.car, index=0, raceline=core.raceline,
                             extras={"core": core}))
    for _ in range(150):
        ob = AgentObservation(states=core.world.car_states(), index=0, time=core.race.time)
        a = agent.act(ob)
        assert a.shape == (2,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        core.step(a[None])
    assert core.race.records[0].progress > 15.0, core.race.records[0].progress
    core.close()


@pytest.mark.parametrize("method", ["ours", "ours-no-cbf", "thakkar", "e2e", "ours-no-curriculum"])
def test_shipped_policy_is_the_one_its_selection_chose(method: str) -> None:
    """mjrace/assets/policies/<name>.selection.json: validation races only, the chosen candidate has the
    most wins (then laps), and the shipped file holds that candidate's step count."""
    from mjrace.agents.policy import POLICY_DIR, read_policy_file
    from mjrace.tracks.registry import SPECS

    sel = json.loads((POLICY_DIR / f"{method}.selection.json").read_text())
    assert sel["tracks"] and all(SPECS[t].group == "val" for t in sel["tracks"])
    assert sel["best"]["key"] == max(c["key"] for c in sel["candidates"])
    assert all(c["races"] == sel["races_per_candidate"] for c in sel["candidates"])
    meta, _ = read_policy_file(POLICY_DIR / f"{method}.zip")
    assert meta["num_timesteps"] == sel["best"]["steps"]


def test_a_policy_file_races_by_its_path(tmp_path: Path, capsys) -> None:
    """`mjrace race --agents FILE.zip,...` races a policy file that is not registered (a run's
    policy.zip), and a missing file is an unknown agent (exit 2)."""
    import shutil

    from mjrace.agents import is_agent, make_agent
    from mjrace.agents.policy import POLICY_DIR
    from mjrace.cli import main

    pol = tmp_path / "my_run_policy.zip"
    shutil.copyfile(POLICY_DIR / "ours.zip", pol)
    assert is_agent(str(pol)) and not is_agent(str(tmp_path / "none.zip"))
    assert make_agent(str(pol)).meta["method"] == "ours"
    out = tmp_path / "race.json"
    assert main(["race", "--agents", str(pol), "--track", "test-1", "--laps", "1",
                 "--json", str(out), "--no-progress"]) == 0
    result = json.loads(out.read_text())
    assert [c["agent"] for c in result["cars"]] == [str(pol)]
    assert result["cars"][0]["laps_completed"] == 1  # ours laps test-1 alone
    assert main(["race", "--agents", f"{tmp_path / 'none.zip'},lqr", "--no-progress"]) == 2
    assert "policy .zip" in capsys.readouterr().err


@pytest.mark.parametrize("enabled", [True, False])
def test_policy_agent_backs_out_when_stuck_unless_disabled(enabled: bool) -> None:
    """A policy that stands still (actor -> zeros) gets the shared reverse-out manoeuvre after
    the grace and stuck times; with recovery disabled the bare policy's action is returned."""
    from mjrace.agents.policy import POLICY_DIR, PolicyAgent, read_policy_file
    from mjrace.control.agent import AgentContext, AgentObservation
    from mjrace.control.recovery import RecoveryConfig
    from mjrace.task.config import make_config
    from mjrace.task.core import RaceCore

    meta, _ = read_policy_file(POLICY_DIR / "e2e.zip")
    rc = RecoveryConfig(enabled=enabled)
    agent = PolicyAgent(lambda obs: np.zeros(2), meta, name="still", recovery=rc)
    core = RaceCore(make_config(None, track="test-1", n_cars=1))
    core.reset(seed=0)
    agent.reset(AgentContext(track=core.track, car=core.car, index=0, raceline=core.raceline,
                             extras={"core": core}))
    actions = []
    for _ in range(int((rc.grace_s + rc.stuck_time_s) / core.dt) + 10):
        a = agent.act(AgentObservation(states=core.world.car_states(), index=0, time=core.race.time))
        actions.append(a)
        core.step(a[None])
    reversing = [a for a in actions if a[0] == rc.reverse_throttle and abs(a[1]) == 1.0]
    if enabled:
        assert reversing and agent.recovery.count == 1
        assert np.all(np.asarray(actions[: int(rc.grace_s / core.dt)]) == 0.0)  # the policy first
    else:
        assert not reversing and all(np.all(a == 0.0) for a in actions)
    core.close()


@pytest.mark.parametrize("forward", [True, False])
def test_a_policy_reversing_into_a_wall_is_driven_off_it(forward: bool) -> None:
    """A policy that only reverses at full lock (actor -> (-1, 1)) backs into a wall and sits
    there: reverse manoeuvres only push it back in, and the race ends it as stuck. With
    ``forward_after_reverse`` the second manoeuvre drives it off forwards, and it is not stuck."""
    from mjrace.agents.policy import POLICY_DIR, PolicyAgent, read_policy_file
    from mjrace.control.agent import AgentContext, AgentObservation
    from mjrace.control.recovery import RecoveryConfig
    from mjrace.task.config import make_config
    from mjrace.task.core import RaceCore

    meta, _ = read_policy_file(POLICY_DIR / "e2e.zip")
    rc = RecoveryConfig(forward_after_reverse=forward)
    agent = PolicyAgent(lambda obs: np.array([-1.0, 1.0]), meta, name="backwards", recovery=rc)
    core = RaceCore(make_config(None, track="test-1", n_cars=1))
    core.reset(seed=0)
    agent.reset(AgentContext(track=core.track, car=core.car, index=0, raceline=core.raceline,
                             extras={"core": core}))
    throttle, vx = [], []
    while core.race.time < 10.0 and not core.race.finished:
        a = agent.act(AgentObservation(states=core.world.car_states(), index=0, time=core.race.time))
        throttle.append(a[0])
        core.step(a[None])
        vx.append(core.world.car_states()[0][3])
    end = core.race.records[0].end_reason
    core.close()
    assert core.race.records[0].wall_collisions > 0  # it does reverse into the wall
    if forward:
        assert end != "stuck" and max(throttle) == rc.forward_throttle and max(vx) > 2.0
    else:
        assert end == "stuck" and max(throttle) < 0 and max(vx) < 2.0


def test_training_evaluation_races_cover_both_start_sides() -> None:
    from mjrace.agents import make_agent
    from mjrace.train.callbacks import EVAL_FIELDS, evaluation_races

    rows = evaluation_races(lambda: make_agent("pure-pursuit"), "pure-pursuit", ["oval"],
                            races_per_track=2, laps=1, steps=7)
    assert [r["ego_start_side"] for r in rows] == ["left", "right"]
    assert all(set(r) == set(EVAL_FIELDS) and r["steps"] == 7 for r in rows)


def test_probe_checkpoint_script(tiny_run, load_script) -> None:
    """scripts/probe_checkpoint.py runs a run's latest checkpoint in its training envs."""
    out, _ = tiny_run
    mod = load_script("probe_checkpoint")
    rep = mod.probe(out, None, 1.0, episodes=3, envs=2, solo=True, seed=0)
    assert rep["ckpt"] == "ckpt_000000256" and sum(rep["ends"].values()) == 3
    assert set(rep["ends"]) <= {"race_finished", "wall_collision", "stuck", "wrong_way", "off_track", "time_limit"}
    with pytest.raises(MjraceError, match="config.yaml"):  # not a run folder: named
        mod.probe(out / "nowhere", None, 1.0, episodes=1, envs=1, solo=True, seed=0)


def _copy_run(tiny_run, tmp_path: Path) -> Path:
    import shutil

    src, _ = tiny_run
    dst = tmp_path / "run"
    shutil.copytree(src, dst)
    return dst


def test_select_checkpoint_races_candidates_on_validation_tracks(tiny_run, tmp_path: Path) -> None:
    """`mjrace select-checkpoint` races the run's snapshots and final policy, writes every race,
    copies the best to policy_val_best.zip, resumes without racing again, and refuses the test
    tracks and an unfinished run."""
    import csv

    from mjrace.cli import main
    from mjrace.train.selection import SelectionConfig, candidates, select_checkpoint

    run = _copy_run(tiny_run, tmp_path)
    cfg = SelectionConfig(tracks=("oval",), opponent="pure-pursuit", races_per_track=2, laps=1,
                          from_frac=0.0, every=1)
    cands = candidates(run, cfg)
    assert cands[-1] == ("policy.zip", 256) and ("snapshots/snap_000000128.zip", 128) in cands
    assert candidates(run, SelectionConfig(from_frac=0.9))[:-1] == []  # the window starts at 230
    seen: list[dict] = []
    summary = select_checkpoint(run, cfg, progress=False, on_candidate=seen.append)
    rows = list(csv.DictReader(open(run / "selection" / "races.csv")))
    assert len(rows) == 2 * len(cands) and len(seen) == len(cands)
    assert [r["ego_start_side"] for r in rows[:2]] == ["left", "right"]
    assert {r["track"] for r in rows} == {"oval"} and {r["opponent"] for r in rows} == {"pure-pursuit"}
    best = summary["best"]
    assert best["key"] == max(c["key"] for c in summary["candidates"])
    assert (run / "policy_val_best.zip").read_bytes() == (run / best["candidate"]).read_bytes()
    again: list[dict] = []
    assert select_checkpoint(run, cfg, progress=False, on_candidate=again.append)["best"] == best
    assert again == []  # resumed: nothing raced twice
    from mjrace.train.plots import plot_runs, plot_selection, plot_wins

    for plot in (plot_selection, plot_wins):  # the figures ship_policies.py draws
        png = plot({"tiny": run}, tmp_path / f"{plot.__name__}.png")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert plot_runs({"tiny": run}, tmp_path / "curves.png", "tiny").stat().st_size > 10_000
    with pytest.raises(ConfigError, match="other settings"):
        select_checkpoint(run, SelectionConfig(tracks=("oval",), opponent="lqr", races_per_track=2, laps=1))
    with pytest.raises(ConfigError, match="leak the test set"):
        SelectionConfig(tracks=("val", "test-1")).track_list()
    assert SelectionConfig().track_list() == ["val-0", "val-1", "val-2", "val-3"]
    (run / "run.json").write_text(json.dumps({"method": "ours", "total_steps": 512}))
    with pytest.raises(MjraceError, match="256 of its 512 steps"):
        candidates(run, cfg)
    assert main(["select-checkpoint", str(tmp_path / "nowhere"), "--no-progress"]) == 2
    assert main(["select-checkpoint", str(run), "--tracks", "test-0", "--no-progress"]) == 2


def test_select_checkpoint_in_worker_processes_gives_the_same_races(tiny_run, tmp_path: Path) -> None:
    import csv

    from mjrace.train.selection import SelectionConfig, select_checkpoint

    run = _copy_run(tiny_run, tmp_path)
    kw = dict(tracks=("oval",), opponent="pure-pursuit", races_per_track=1, laps=1, from_frac=0.0, every=1)
    select_checkpoint(run, SelectionConfig(**kw, workers=2), progress=False)
    par = sorted(csv.DictReader(open(run / "selection" / "races.csv")), key=lambda r: r["candidate"])
    import shutil

    shutil.rmtree(run / "selection")
    select_checkpoint(run, SelectionConfig(**kw), progress=False)
    ser = sorted(csv.DictReader(open(run / "selection" / "races.csv")), key=lambda r: r["candidate"])
    assert par == ser and len(ser) == 2


def test_linear_learning_rate_decays_over_the_whole_run(tmp_path: Path) -> None:
    """ppo.learning_rate_final_frac: the step size falls linearly over the run's total steps,
    is logged per rollout in curves.csv, and continues on the same line after a resume."""
    import csv

    from mjrace.train.config import LinearLearningRate
    from mjrace.train.trainer import train

    over = {**TINY, "env.race.max_time_s": 1.0, "ppo.learning_rate_final_frac": 0.1, "ppo.learning_rate": 1e-3}
    out = tmp_path / "lr"
    train("ours", steps=256, out=out, overrides=over, progress=False)
    rows = list(csv.DictReader(open(out / "curves.csv")))
    lr = [float(r["learning_rate"]) for r in rows]
    assert lr == pytest.approx([1e-3 * (0.1 + 0.9 * (1 - s / 256)) for s in (128, 256)])
    train("ours", steps=512, out=out, overrides=over, resume=True, progress=False)
    rows = list(csv.DictReader(open(out / "curves.csv")))
    assert [float(r["learning_rate"]) for r in rows][2:] == pytest.approx([1e-3 * (0.1 + 0.9 * (1 - s / 512)) for s in (384, 512)])
    assert LinearLearningRate(1.0, 0.5)(0.5) == 0.75
    constant = load_method_config("ours").ppo
    assert constant.learning_rate_final_frac == 1.0 and constant.schedule() == constant.learning_rate
    with pytest.raises(ConfigError, match="ppo.learning_rate_final_frac"):
        load_method_config("ours", {"ppo.learning_rate_final_frac": 1.5})
