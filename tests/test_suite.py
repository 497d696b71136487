"""dm_control-style suite-wide checks: every task, specs, determinism, reward range."""

from __future__ import annotations

import numpy as np
import pytest

from mjrace import suite
from mjrace.errors import UnknownNameError


@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_task_specs_determinism_reward_range(domain, task):
    def run(seed):
        env = suite.load(domain, task, task_kwargs={"random": seed},
                         environment_kwargs={"track": "test-0"})
        obs_spec = env.observation_spec()
        rspec = env.reward_spec()
        ts = env.reset()
        assert ts.first()
        trace = []
        rng = np.random.default_rng(0)
        for _ in range(40):
            for name, spec in obs_spec.items():
                v = ts.observation[name]
                spec.validate(v)
                assert np.all(np.isfinite(v)), name
            a = env.action_spec().generate_value() + rng.uniform(-1, 1, 2) * [0.5, 0.2]
            a[0] = abs(a[0]) + 0.3
            ts = env.step(np.clip(a, -1, 1))
            if ts.reward is not None:
                assert rspec.minimum <= ts.reward <= rspec.maximum
            trace.append(np.concatenate([ts.observation[k] for k in obs_spec]))
            if ts.last():
                break
        env.close()
        return np.array(trace)

    a, b = run(7), run(7)
    assert np.array_equal(a, b)


def test_tags_and_unknown_names():
    assert ("race", "head_to_head") in suite.tasks_by_tag("multi_agent")
    with pytest.raises(UnknownNameError, match="time_trial"):
        suite.load("race", "drag_race")
    with pytest.raises(UnknownNameError, match="race"):
        suite.load("rally", "time_trial")
