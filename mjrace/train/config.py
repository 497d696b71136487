"""Method configurations of the training stack: one YAML file per method, validated.

A method file (``mjrace/train/configs/<method>.yaml``, RL Zoo style) has the sections of
:class:`MethodConfig`; every key is required and typed, so a typo or a wrong type fails at load
time with the file and the key in the message (:class:`~mjrace.errors.ConfigError`).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from mjrace.errors import ConfigError, UnknownNameError
from mjrace.task.config import make_config
from mjrace.train.opponents import PoolConfig

CONFIG_DIR = Path(__file__).parent / "configs"
#: Vector env kinds of ``training.vec_env`` (see :class:`TrainingConfig`).
VEC_ENVS = ("batched", "subproc", "dummy")


@dataclass(frozen=True)
class CurriculumConfig:
    """The t_s schedule (DESIGN.md "Tire curriculum"): t_s = clip((t - t_start)/(t_end - t_start), 0, 1).

    Attributes:
        enabled: run the curriculum; otherwise t_s = 1 (the real tire, no shield) throughout.
        tire: the curriculum drives the tire model (eq. 4).
        cbf: the curriculum drives the CBF lambdas (the shield fades out as t_s -> 1).
        t_start_frac: t_start as a fraction of the run's total steps (paper: 500k of 2M = 0.25).
        t_end_frac: t_end as a fraction of the total steps (paper: 1.5M of 2M = 0.75).
    """

    enabled: bool
    tire: bool
    cbf: bool
    t_start_frac: float
    t_end_frac: float


@dataclass(frozen=True)
class PPOConfig:
    """Stable-Baselines3 PPO hyperparameters (names as in ``stable_baselines3.PPO``).

    Attributes:
        learning_rate: Adam step size.
        n_steps: steps per environment per rollout.
        batch_size: minibatch size.
        n_epochs: passes over each rollout.
        gamma: discount factor.
        gae_lambda: GAE lambda.
        clip_range: PPO ratio clip.
        ent_coef: entropy bonus weight.
        vf_coef: value loss weight.
        max_grad_norm: gradient norm clip.
        log_std_init: initial log standard deviation of the Gaussian around the tanh mean.
        learning_rate_final_frac: the step size at the end of the run as a fraction of
            ``learning_rate``, reached linearly over the run's total steps (1.0, the default: a
            constant step size; :class:`LinearLearningRate`). A decaying step size is one
            candidate cure for the late-training decline (docs/training.md).
        target_kl: stop a rollout's update epochs early once the approximate KL divergence
            between the old and the new policy passes 1.5 x this (SB3's ``target_kl``); 0, the
            default, never stops early. The shipped runs' updates move the policy by an
            approx_kl of 0.015 at the start and 0.1 after 1M steps as its std shrinks; a bound
            on the step is a candidate cure for the late-training decline (docs/training.md).
    """

    learning_rate: float
    n_steps: int
    batch_size: int
    n_epochs: int
    gamma: float
    gae_lambda: float
    clip_range: float
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    log_std_init: float
    learning_rate_final_frac: float = 1.0
    target_kl: float = 0.0

    def schedule(self) -> LinearLearningRate | float:
        """What SB3's ``learning_rate`` gets: a float, or the linear schedule."""
        if self.learning_rate_final_frac == 1.0:
            return self.learning_rate
        return LinearLearningRate(self.learning_rate, self.learning_rate * self.learning_rate_final_frac)


@dataclass(frozen=True)
class LinearLearningRate:
    """A step size going linearly from ``start`` to ``end`` over a run.

    SB3 calls it with ``progress_remaining`` (1 at the run's first step, 0 at its last, counted
    over the run's total steps, so a resumed run continues the same line). A module-level class,
    so that a checkpoint pickles it by reference.
    """

    start: float
    end: float

    def __call__(self, progress_remaining: float) -> float:
        return self.end + (self.start - self.end) * progress_remaining


@dataclass(frozen=True)
class NetworkConfig:
    """Policy and value networks (paper: 8 layers x 128, Tanh).

    Attributes:
        layers: hidden layers of each network.
        units: units per hidden layer.
        activation: ``tanh`` or ``relu``.
        squash: where the Tanh that bounds the action sits: ``mean`` (on the Gaussian's mean,
            the samples clipped to the box: the paper's layer, and every shipped policy's) or
            ``sample`` (on the sample: a squashed Gaussian whose race-time action is the
            behaviour's median; :mod:`mjrace.agents.networks`).
    """

    layers: int
    units: int
    activation: str
    squash: str = "mean"


@dataclass(frozen=True)
class TrainingConfig:
    """How a run is executed.

    Attributes:
        total_steps: environment steps of the run (``--steps`` overrides).
        n_envs: parallel environments (one track each, cycling through ``tracks``).
        tracks: track set name of the registry (``paper16``) used for training.
        vec_env: ``batched`` (the environments split over ``workers`` processes, each stepping
            its share in turn: :mod:`mjrace.train.vec_env`), ``subproc`` (one process per env)
            or ``dummy`` (all in this process). The same seed gives the same episodes in all
            three; they differ in wall time only.
        seed: seed of the run.
        checkpoint_every: steps between checkpoints (model, optimiser, normalisation).
        snapshot_every: steps between policy snapshots added to the self-play pool (0: none).
        normalize_obs: running mean/std normalisation of observations (VecNormalize).
        normalize_reward: return-based reward scaling (VecNormalize).
        clip_obs: normalised observations are clipped to this.
        device: torch device, ``auto``, ``cpu`` or ``cuda``.
        workers: worker processes of the ``batched`` vector env; 0 = one per CPU core this
            process may use (at most one per environment).
        update_threads: torch threads of the PPO update (collecting uses one: the workers
            need the cores then); 0 = the cores the run keeps busy while collecting (its
            batched workers, its subproc envs, 1 for dummy: ``vec_env.run_cores``).
    """

    total_steps: int
    n_envs: int
    tracks: str
    vec_env: str
    seed: int
    checkpoint_every: int
    snapshot_every: int
    normalize_obs: bool
    normalize_reward: bool
    clip_obs: float
    device: str
    workers: int = 0
    update_threads: int = 0


@dataclass(frozen=True)
class EvaluationConfig:
    """The periodic evaluation races (the paper's "wins across training").

    Attributes:
        every: steps between evaluations (0: none).
        tracks: track set of the held-out test tracks.
        opponent: agent name raced against.
        races_per_track: races per track per evaluation (start sides drawn from the seed).
        laps: laps per race.
    """

    every: int
    tracks: str
    opponent: str
    races_per_track: int
    laps: int


@dataclass(frozen=True)
class OpponentsConfig:
    """The opponent pool (:class:`~mjrace.train.opponents.PoolConfig`).

    Attributes:
        agents: registered classical agents in the pool (missing ones are skipped).
        follower_weight: chance weight of the racing-line follower.
        agent_weight: chance weight of each classical agent.
        snapshot_weight: chance weight of the policy snapshots together.
        speed_min: lowest speed factor of the follower.
        speed_max: highest speed factor of the follower.
        max_snapshots: snapshots kept in the pool.
        solo_fraction: fraction of the training environments (rounded to whole ones, taken
            from the end of the list) in which the learner drives alone, as in ``TimeTrial-v0``,
            so that it also meets the lone-car observation it is evaluated on. Optional (0 when
            absent), so that runs saved before it existed still resume.
    """

    agents: list
    follower_weight: float
    agent_weight: float
    snapshot_weight: float
    speed_min: float
    speed_max: float
    max_snapshots: int
    solo_fraction: float = 0.0


@dataclass(frozen=True)
class MethodConfig:
    """One training method (``ours``, ``ours-no-cbf``, ``thakkar``, ``e2e``).

    Attributes:
        method: the method's name (the agent name of the trained policy).
        description: one line.
        env: :class:`~mjrace.task.config.EnvConfig` overrides of the training environments
            (observation reference, target source, CBF shield, race rules, reward weights).
        curriculum: the t_s schedule.
        ppo: PPO hyperparameters.
        network: network sizes.
        training: run settings.
        evaluation: periodic evaluation races.
        opponents: the opponent pool.
        source: the file it was read from.
    """

    method: str
    description: str
    env: dict
    curriculum: CurriculumConfig
    ppo: PPOConfig
    network: NetworkConfig
    training: TrainingConfig
    evaluation: EvaluationConfig
    opponents: OpponentsConfig
    source: str = ""

    def env_config(self, **extra: Any):
        """The training :class:`~mjrace.task.config.EnvConfig` (plus ``extra`` overrides)."""

        return make_config(None, **_merge(self.env, extra))

    def pool_config(self):
        o = self.opponents
        return PoolConfig(
            agents=tuple(o.agents), follower_weight=o.follower_weight, agent_weight=o.agent_weight,
            snapshot_weight=o.snapshot_weight, speed_range=(o.speed_min, o.speed_max),
            max_snapshots=o.max_snapshots,
        )

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("source")
        return d


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def method_names() -> list[str]:
    """Names of the shipped method files."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def _type_ok(value: Any, tp: Any) -> bool:
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is bool:
        return isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if tp is list:
        return isinstance(value, list)
    if tp is dict:
        return isinstance(value, dict)
    return True


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _build(cls: type, data: Any, where: str, source: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: key '{where}' must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.name != "source"]
    names = {f.name for f in fields}
    unknown = sorted(set(data) - names)
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"{source}: unknown key '{prefix}{unknown[0]}'; valid keys: {sorted(names)}")
    kwargs = {}
    for f in fields:
        key = f"{where}.{f.name}" if where else f.name
        if f.name not in data:
            if f.default is not dataclasses.MISSING:  # a key added later: optional, documented
                kwargs[f.name] = f.default
                continue
            raise ConfigError(f"{source}: missing key '{key}'")
        tp = hints[f.name]
        value = data[f.name]
        if dataclasses.is_dataclass(tp):
            value = _build(typing.cast(type, tp), value, key, source)  # a type hint: a class
        elif not _type_ok(value, tp):
            raise ConfigError(
                f"{source}: key '{key}' must be {_type_name(tp)}, got {type(value).__name__} {value!r}"
            )
        elif tp is float:
            value = float(value)
        kwargs[f.name] = value
    return cls(**kwargs)


def _check(cfg: MethodConfig, source: str) -> None:
    def bad(key: str, msg: str) -> ConfigError:
        return ConfigError(f"{source}: key '{key}' {msg}")

    try:
        make_config(None, **cfg.env)
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: key 'env': {exc}") from None
    c = cfg.curriculum
    if not 0.0 <= c.t_start_frac < c.t_end_frac <= 1.0:
        raise bad("curriculum", f"needs 0 <= t_start_frac < t_end_frac <= 1, got {c.t_start_frac}, {c.t_end_frac}")
    p = cfg.ppo
    for k in ("n_steps", "batch_size", "n_epochs"):
        if getattr(p, k) < 1:
            raise bad(f"ppo.{k}", f"must be >= 1, got {getattr(p, k)}")
    if not 0.0 <= p.learning_rate_final_frac <= 1.0:
        raise bad("ppo.learning_rate_final_frac", f"must be in [0, 1], got {p.learning_rate_final_frac}")
    if not p.target_kl >= 0.0:
        raise bad("ppo.target_kl", f"must be >= 0 (0: no early stop), got {p.target_kl}")
    if cfg.network.activation not in ("tanh", "relu"):
        raise bad("network.activation", f"must be 'tanh' or 'relu', got {cfg.network.activation!r}")
    if cfg.network.squash not in ("mean", "sample"):
        raise bad("network.squash", f"must be 'mean' or 'sample', got {cfg.network.squash!r}")
    if cfg.network.layers < 1 or cfg.network.units < 1:
        raise bad("network", "layers and units must be >= 1")
    t = cfg.training
    if t.vec_env not in VEC_ENVS:
        raise bad("training.vec_env", f"must be one of {', '.join(map(repr, VEC_ENVS))}, got {t.vec_env!r}")
    if t.update_threads < 0:
        raise bad("training.update_threads", f"must be >= 0 (0: one per CPU core), got {t.update_threads}")
    if t.workers < 0:
        raise bad("training.workers", f"must be >= 0 (0: one per CPU core), got {t.workers}")
    if t.device not in ("auto", "cpu", "cuda"):
        raise bad("training.device", f"must be 'auto', 'cpu' or 'cuda', got {t.device!r}")
    for k in ("total_steps", "n_envs", "checkpoint_every"):
        if getattr(t, k) < 1:
            raise bad(f"training.{k}", f"must be >= 1, got {getattr(t, k)}")
    o = cfg.opponents
    if not all(isinstance(a, str) for a in o.agents):
        raise bad("opponents.agents", "must be a list of agent names")
    if not 0 < o.speed_min <= o.speed_max:
        raise bad("opponents", f"needs 0 < speed_min <= speed_max, got {o.speed_min}, {o.speed_max}")
    if not 0.0 <= o.solo_fraction <= 1.0:
        raise bad("opponents.solo_fraction", f"must be in [0, 1], got {o.solo_fraction}")
    if cfg.evaluation.laps < 1 or cfg.evaluation.races_per_track < 1:
        raise bad("evaluation", "laps and races_per_track must be >= 1")


def parse_method_config(data: Any, source: str) -> MethodConfig:
    """A :class:`MethodConfig` from parsed YAML ``data``; errors name ``source`` and the key."""
    cfg = _build(MethodConfig, data, "", source)
    cfg = dataclasses.replace(cfg, source=source)
    _check(cfg, source)
    return cfg


def _read_with_bases(p: Path, chain: tuple[Path, ...]) -> Any:
    """The YAML mapping of ``p`` with its ``extends:`` base (a shipped method name or a YAML path
    relative to ``p``) merged underneath, recursively."""
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    if not isinstance(data, dict) or "extends" not in data:
        return data
    base_ref = data.pop("extends")
    if not isinstance(base_ref, str) or not base_ref:
        raise ConfigError(f"{p}: 'extends' must name a method or a YAML file, got {base_ref!r}")
    if "method" not in data:
        raise ConfigError(f"{p}: a config that extends another must set its own 'method'")
    if base_ref.endswith((".yaml", ".yml")):
        base_path = (p.parent / base_ref).resolve()
    else:
        base_path = (CONFIG_DIR / f"{base_ref}.yaml").resolve()
    if not base_path.exists():
        raise ConfigError(f"{p}: 'extends: {base_ref}': no such method or file ({base_path})")
    if base_path in chain or base_path == p.resolve():
        raise ConfigError(f"{p}: 'extends' forms a cycle through {base_path}")
    base = _read_with_bases(base_path, (*chain, p.resolve()))
    if not isinstance(base, dict):
        raise ConfigError(f"{base_path}: the file must hold a mapping")
    return _merge(base, data)


def load_method_config(name_or_path: str | Path, overrides: dict | None = None) -> MethodConfig:
    """The configuration of method ``name_or_path`` (a shipped name or a YAML file path).

    A file may start from another with ``extends: <method or path.yaml>``: the base's mapping,
    with this file's keys merged over it (nested sections key by key). The merged mapping must
    still hold every key.

    ``overrides``: dotted keys to values (``{"training.n_envs": 2}``), applied before validation.
    """
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        if not p.exists():
            raise ConfigError(f"method config file {str(p)!r} does not exist")
    else:
        p = CONFIG_DIR / f"{name_or_path}.yaml"
        if not p.exists():
            raise UnknownNameError(f"unknown method {str(name_or_path)!r}; valid methods: {', '.join(method_names())}")
    data = _read_with_bases(p, ())
    if overrides:
        if not isinstance(data, dict):
            raise ConfigError(f"{p}: the file must hold a mapping")
        for key, value in overrides.items():
            node = data
            parts = key.split(".")
            for part in parts[:-1]:
                if not isinstance(node.get(part), dict):
                    raise ConfigError(f"{p}: override key '{key}': '{part}' is not a section")
                node = node[part]
            if parts[-1] not in node and not (len(parts) > 1 and parts[0] == "env"):
                raise ConfigError(f"{p}: override key '{key}' does not exist")
            node[parts[-1]] = value
    return parse_method_config(data, str(p))

