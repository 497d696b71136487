"""Record the fixed-seed race and tournament that ``tests/test_golden.py`` compares against.

Run after an *intended* change of behaviour (physics, controllers, racing line, policies)::

    MUJOCO_GL=egl python scripts/record_golden.py

and commit ``tests/data/golden_*.json`` with the change: the JSON diff shows what changed. A
refactor that should change nothing must pass the test without recording.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from golden import GOLDEN_DIR, golden_race, golden_tournament  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=GOLDEN_DIR, help="folder of the golden files")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, result in (("race", golden_race()), ("tournament", golden_tournament(args.out / "tmp"))):
        path = args.out / f"golden_{name}.json"
        path.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
