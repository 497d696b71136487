"""The curriculum schedule t_s(t) and the callback that applies it in every worker.

``t_s = clip((t - t_start) / (t_end - t_start), 0, 1)`` over training steps ``t`` (DESIGN.md
"Tire curriculum"; the paper uses t_start = 500k, t_end = 1.5M). t_s drives the tire model
(eq. 4: near-kinematic at 0, the real tire at 1) and the CBF lambdas (eq. 6: the shield fades
out as t_s -> 1). The value is set in every environment of the vector env through
``VecEnv.env_method("set_curriculum", ...)``, which reaches each ``SubprocVecEnv`` worker.
"""

from __future__ import annotations

from dataclasses import dataclass

from stable_baselines3.common.callbacks import BaseCallback

from mjrace.train.config import CurriculumConfig


@dataclass(frozen=True)
class Schedule:
    """The t_s ramp in absolute steps.

    Attributes:
        enabled: when False, t_s is 1 at every step.
        t_start: step at which t_s leaves 0.
        t_end: step at which t_s reaches 1.
    """

    enabled: bool
    t_start: float
    t_end: float

    @classmethod
    def from_config(cls, cfg: CurriculumConfig, total_steps: int) -> Schedule:
        """The schedule of ``cfg`` scaled to a run of ``total_steps``."""
        return cls(cfg.enabled, cfg.t_start_frac * total_steps, cfg.t_end_frac * total_steps)

    def __call__(self, t: float) -> float:
        if not self.enabled:
            return 1.0
        if self.t_end <= self.t_start:
            return 1.0 if t >= self.t_end else 0.0
        return float(min(1.0, max(0.0, (t - self.t_start) / (self.t_end - self.t_start))))


class CurriculumCallback(BaseCallback):
    """Sets t_s in every worker at the start of each rollout (and logs it).

    Updating per rollout (every ``n_envs * n_steps`` steps, 4,096 by default) keeps the
    inter-process traffic negligible; over a ramp of 1M steps that is 250 increments.
    """

    def __init__(self, schedule: Schedule, tire: bool, cbf: bool) -> None:
        super().__init__()
        self.schedule = schedule
        self.tire = tire
        self.cbf = cbf
        self.t_s = schedule(0)

    def apply(self, venv, steps: int) -> float:
        self.t_s = self.schedule(steps)
        venv.env_method("set_curriculum", self.t_s, self.tire, self.cbf)
        return self.t_s

    def _on_training_start(self) -> None:
        self.apply(self.training_env, self.num_timesteps)

    def _on_rollout_start(self) -> None:
        self.apply(self.training_env, self.num_timesteps)
        self.logger.record("curriculum/t_s", self.t_s)

    def _on_step(self) -> bool:
        return True
