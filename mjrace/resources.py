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
