"""Cached loading of tracks, cars and racing lines for the environments.

Sixteen environments in one process (a ``DummyVecEnv``) on the same track share one
:class:`~mjrace.tracks.Track` and one racing line instead of recomputing them; across
processes and runs the racing lines come from the disk cache of
:mod:`mjrace.task.raceline_cache`.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from mjrace.raceline import compute_raceline
from mjrace.task.raceline_cache import cached_raceline
from mjrace.tracks.registry import load_track
from mjrace.vehicle import load_car


@lru_cache(maxsize=64)
def track(name_or_path: str, scale: float = 1.0):
    """The track registered as ``name_or_path`` or read from that TUM CSV file."""
    return load_track(name_or_path, scale=scale)


@lru_cache(maxsize=16)
def car(name_or_path: str):
    """The vehicle parameters named ``name_or_path`` (or read from that file)."""
    return load_car(name_or_path)


_RACELINES: dict[tuple, tuple[Any, Any]] = {}


def raceline(track_obj, car_params, width: float | None = None):
    """The racing line of ``track_obj`` for ``car_params`` (cached per track object and car)."""
    key = (id(track_obj), track_obj.length, getattr(car_params, "name", None), width)
    if key not in _RACELINES:
        line = cached_raceline(track_obj, car_params, width,
                               lambda: compute_raceline(track_obj, width=width, car=car_params))  # fmt: skip
        _RACELINES[key] = (track_obj, line)
    return _RACELINES[key][1]
