"""Where the package's shipped files are: car parameter sets, tracks, trained policies.

They live inside the package (``mjrace/assets/``) and travel with the wheel, so an installed
mjrace finds them from any working directory; nothing is fetched at run time. Found through
:mod:`importlib.resources` (a wheel is installed unzipped, so the folders are plain paths).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: The package's assets folder.
ASSETS_DIR = Path(str(files("mjrace") / "assets"))
#: Vehicle parameter sets (``<name>.yaml``).
CARS_DIR = ASSETS_DIR / "cars"
#: Shipped tracks (TUM CSV files).
TRACKS_DIR = ASSETS_DIR / "tracks"
#: Trained policies (``<name>.zip`` and their selection and curves files).
POLICIES_DIR = ASSETS_DIR / "policies"

#: Environment variable naming mjrace's cache folder (default ``~/.cache/mjrace``).
CACHE_DIR_ENV = "MJRACE_CACHE_DIR"
#: Environment variable that switches the caches off when ``0``.
CACHE_SWITCH_ENV = "MJRACE_CACHE"


def cache_root() -> Path | None:
    """mjrace's cache folder for what it computes once per machine (racing lines, the native
    tire library), or None when :data:`CACHE_SWITCH_ENV` is ``0``. Nothing in it is needed:
    a missing or damaged entry is computed again."""
    import os

    if os.environ.get(CACHE_SWITCH_ENV, "1") == "0":
        return None
    root = os.environ.get(CACHE_DIR_ENV) or os.path.join(os.path.expanduser("~"), ".cache", "mjrace")
    return Path(root)
