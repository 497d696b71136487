"""An on-disk cache of racing lines, so that every new process does not solve them again.

A training run builds its 16 environments in worker processes, each of which computed its
track's racing line from scratch (1-3 s for a paper16 track: a QP sequence and a speed
profile); so did every tournament worker and every ``mjrace race``. The line depends only on
the track (centerline, widths, elevation and banking), the car's parameters, the width kept
clear and the code that computes it, so :func:`cached_raceline` keys a pickle of it on a hash
of exactly these: the track's arrays, the car's parameters, the width, and the source of the
``mjrace.raceline`` package, of the track model and of its crossings (any code change there misses the cache).
A hit returns the very same floats as a fresh computation (a pickle round trip is exact).

The folder is ``racelines/`` in :func:`mjrace.resources.cache_root` (``$MJRACE_CACHE_DIR`` or
``~/.cache/mjrace``); set
``MJRACE_CACHE=0`` to switch the cache off. Entries are written atomically (temporary file,
then rename), so concurrent workers never read half a file; an unreadable entry is computed
again and overwritten.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import fields, is_dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from mjrace import raceline as raceline_pkg
from mjrace.resources import cache_root
from mjrace.tracks import track as track_module


def cache_dir() -> Path | None:
    """The racing-line cache folder, or None when the cache is switched off."""
    root = cache_root()
    return None if root is None else root / "racelines"


@lru_cache(maxsize=1)
def _code_hash() -> str:
    """Hash of the source files whose change can change a racing line."""
    h = hashlib.sha256()
    tracks = Path(track_module.__file__).parent
    files = sorted(Path(raceline_pkg.__file__).parent.glob("*.py")) + [tracks / "track.py", tracks / "crossings.py"]
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _update(h: Any, value: Any) -> None:
    """Feed ``value`` (arrays, numbers, strings, dataclasses, sequences, None) into ``h``."""
    if value is None or isinstance(value, bool | int | float | str):
        h.update(repr(value).encode())
    elif isinstance(value, np.ndarray):
        h.update(str(value.dtype).encode() + str(value.shape).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif is_dataclass(value) and not isinstance(value, type):
        h.update(type(value).__name__.encode())
        for f in fields(value):
            h.update(f.name.encode())
            _update(h, getattr(value, f.name))
    elif isinstance(value, list | tuple):
        h.update(b"[")
        for v in value:
            _update(h, v)
        h.update(b"]")
    else:
        h.update(repr(value).encode())


def raceline_key(track: Any, car_params: Any, width: float | None) -> str:
    """The cache key of the racing line of ``track`` for ``car_params`` keeping ``width`` clear."""
    h = hashlib.sha256(_code_hash().encode())
    s = track.s_points
    z = track.elevation(s) if track.has_elevation else None
    bank = track.banking(s) if track.has_banking else None
    parts = [track.points, s, track.width_left(s), track.width_right(s), track.sampling, z, bank,
             car_params, width]  # fmt: skip
    for p in parts:
        _update(h, p)
    return h.hexdigest()[:32]


def cached_raceline(track: Any, car_params: Any, width: float | None, compute: Callable[[], Any]) -> Any:
    """The racing line from the cache, or ``compute()`` stored there first."""
    folder = cache_dir()
    if folder is None:
        return compute()
    path = folder / f"{raceline_key(track, car_params, width)}.pkl"
    if path.exists():
        try:
            with path.open("rb") as fh:
                return pickle.load(fh)
        except Exception as exc:  # a damaged entry: compute it again below
            warnings.warn(f"mjrace: unreadable racing-line cache entry {path} ({exc}); recomputing",
                          RuntimeWarning, stacklevel=2)  # fmt: skip
    line = compute()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            pickle.dump(line, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except OSError as exc:  # a read-only home: run without the cache
        warnings.warn(f"mjrace: cannot write the racing-line cache in {folder} ({exc})",
                      RuntimeWarning, stacklevel=2)  # fmt: skip
    return line
