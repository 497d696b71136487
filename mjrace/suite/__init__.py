"""mjrace's dm_control task suite: ``control.Environment`` s over a ``mujoco.Physics``.

    from mjrace import suite
    env = suite.load("race", "head_to_head", task_kwargs={"random": 0})
    time_step = env.reset()
    env.physics.named.data.qpos["car0_free"]          # dm_control's named accessors
    pixels = env.physics.render(camera_id="car0_chase")

Domains are modules of this package with a ``SUITE`` (a ``dm_control.utils.containers.TaggedTasks``)
of task functions; :data:`ALL_TASKS` lists ``(domain, task)`` pairs and :data:`TAGS` the tags.
The OpenGL backend: ``import mjrace`` (which every ``mjrace.suite`` import runs first) picks
``MUJOCO_GL=egl`` when none is chosen and there is no display; with a display, dm_control's
viewer gets its GLFW window.
"""

from __future__ import annotations

from typing import Any

from mjrace.errors import UnknownNameError
from mjrace.suite import race

_DOMAINS = {"race": race}

ALL_TASKS: tuple[tuple[str, str], ...] = tuple(
    (domain, task) for domain, module in _DOMAINS.items() for task in module.SUITE
)
TAGS: tuple[str, ...] = tuple(sorted({tag for m in _DOMAINS.values() for tag in m.SUITE.tags()}))


def tasks_by_tag(tag: str) -> tuple[tuple[str, str], ...]:
    """``(domain, task)`` pairs carrying ``tag``."""
    return tuple((d, t) for d, m in _DOMAINS.items() for t in m.SUITE.tagged(tag))


def load(
    domain_name: str,
    task_name: str,
    task_kwargs: dict[str, Any] | None = None,
    environment_kwargs: dict[str, Any] | None = None,
) -> race.RaceEnvironment:
    """The ``control.Environment`` of ``domain_name``/``task_name``.

    Args:
        task_kwargs: keyword arguments of the task function (``random``: seed;
            ``opponent``: an agent name, agent or callable).
        environment_kwargs: ``control.Environment`` arguments (``time_limit``,
            ``flat_observation``) and environment configuration overrides (fields of
            :class:`~mjrace.task.config.EnvConfig`, e.g. ``{"reward": {"k_time": 1.0}}``).
    """
    if domain_name not in _DOMAINS:
        raise UnknownNameError(f"unknown domain {domain_name!r}; valid: {sorted(_DOMAINS)}")
    suite = _DOMAINS[domain_name].SUITE
    if task_name not in suite:
        raise UnknownNameError(
            f"unknown task {task_name!r} of domain {domain_name!r}; valid: {sorted(suite)}"
        )
    kwargs = dict(task_kwargs or {})
    if environment_kwargs is not None:
        kwargs["environment_kwargs"] = environment_kwargs
    return suite[task_name](**kwargs)
