"""The racing task that every interface shares: the race core, its configuration, observation
and reward.

:class:`~mjrace.task.core.RaceCore` steps a :class:`~mjrace.sim.world.World` with its race
bookkeeping, lidar, CBF shields and high-level targets, and scores every car;
:mod:`~mjrace.task.config` holds the :class:`~mjrace.task.config.EnvConfig` tree,
:mod:`~mjrace.task.observation` the paper's observation vector, :mod:`~mjrace.task.reward` the
reward terms, :mod:`~mjrace.task.assets` the cached tracks, cars and racing lines. It sits below
the agent registry (a learned agent observes through the task's :class:`Observer`) and below the
Gymnasium, PettingZoo and dm_control interfaces.
"""
