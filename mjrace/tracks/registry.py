"""Named tracks: the paper's 16 training tracks, held-out test tracks and an oval.

Groups:

* ``"paper16"``: ``paper16-{cw|ccw}-{steep|moderate}-{0..3}`` — the paper's training set
  (8 clockwise, 8 counter-clockwise; per side 4 steep and 4 moderate), generated with seeds
  0-3 of each (direction, turns) class.
* ``"test"``: ``test-0`` (ccw, steep), ``test-1`` (cw, moderate), ``test-2`` (cw, steep),
  generated from seeds :data:`TEST_SEED_BASE` and up that no training set uses
  (:func:`training_seeds` and :func:`check_disjoint` state and check that).
* ``"val"``: ``val-0`` .. ``val-3`` (one per (direction, turns) class), generated from seeds
  :data:`VAL_SEED_BASE` and up, disjoint from both: the tracks on which a training run's
  checkpoints are compared (:mod:`mjrace.train.selection`), so that choosing a checkpoint never
  looks at the test tracks.
* ``"basic"``: ``oval`` — an elliptical oval for smoke tests.

Generated tracks are cached (``lru_cache``): the same name returns the same object, so treat
tracks as immutable.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from mjrace.errors import TrackError, UnknownNameError
from mjrace.tracks.generator import generate_track, oval_track
from mjrace.tracks.io import read_tum
from mjrace.tracks.track import Track

#: Seeds per (direction, turns) class in the paper16 training set.
PAPER16_SEEDS: tuple[int, ...] = (0, 1, 2, 3)
#: Test tracks use seeds from here on; training sets must stay below it.
TEST_SEED_BASE: int = 1000
#: (direction, turns) of test-0, test-1, test-2.
TEST_CLASSES: tuple[tuple[str, str], ...] = (("ccw", "steep"), ("cw", "moderate"), ("cw", "steep"))
#: Validation tracks use seeds from here up to TEST_SEED_BASE; training sets stay below it.
VAL_SEED_BASE: int = 500
#: (direction, turns) of val-0, val-1, ...: every class of the training set once.
VAL_CLASSES: tuple[tuple[str, str], ...] = (("ccw", "steep"), ("cw", "moderate"), ("cw", "steep"), ("ccw", "moderate"))


@dataclass(frozen=True)
class TrackSpec:
    """How a registry track is made.

    Attributes:
        name: registry name.
        group: ``"paper16"``, ``"val"``, ``"test"`` or ``"basic"``.
        seed: generator seed (``None`` for analytic tracks).
        direction: ``"cw"`` or ``"ccw"``.
        turns: ``"moderate"`` or ``"steep"`` (``None`` for analytic tracks).
    """

    name: str
    group: str
    seed: int | None
    direction: str
    turns: str | None


def _specs() -> dict[str, TrackSpec]:
    out: dict[str, TrackSpec] = {}
    for direction in ("cw", "ccw"):
        for turns in ("steep", "moderate"):
            for i, seed in enumerate(PAPER16_SEEDS):
                name = f"paper16-{direction}-{turns}-{i}"
                out[name] = TrackSpec(name, "paper16", seed, direction, turns)
    for group, base, classes in (("test", TEST_SEED_BASE, TEST_CLASSES), ("val", VAL_SEED_BASE, VAL_CLASSES)):
        for i, (direction, turns) in enumerate(classes):
            name = f"{group}-{i}"
            out[name] = TrackSpec(name, group, base + i, direction, turns)
    out["oval"] = TrackSpec("oval", "basic", None, "ccw", None)
    return out


SPECS: dict[str, TrackSpec] = _specs()
GROUPS: tuple[str, ...] = ("paper16", "val", "test", "basic")


def track_names(group: str | None = None) -> list[str]:
    """Registry names, all or of one group (``"paper16"``, ``"val"``, ``"test"``, ``"basic"``)."""
    if group is None:
        return list(SPECS)
    if group not in GROUPS:
        raise UnknownNameError(f"unknown track group {group!r}; valid groups: {', '.join(GROUPS)}")
    return [n for n, sp in SPECS.items() if sp.group == group]


def training_seeds() -> set[tuple[int, str, str | None]]:
    """``(seed, direction, turns)`` triples used by training groups."""
    return {(sp.seed, sp.direction, sp.turns) for sp in SPECS.values()
            if sp.group == "paper16" and sp.seed is not None}


def check_disjoint() -> None:
    """Raise TrackError if a test or validation track shares its generator settings with a
    training track, or a validation track's seed is in the test range."""
    train = training_seeds()
    lo_hi = {"val": (VAL_SEED_BASE, TEST_SEED_BASE), "test": (TEST_SEED_BASE, None)}
    for sp in SPECS.values():
        if sp.group not in lo_hi:
            continue
        lo, hi = lo_hi[sp.group]
        if ((sp.seed, sp.direction, sp.turns) in train or sp.seed is None or sp.seed < lo
                or (hi is not None and sp.seed >= hi)):
            raise TrackError(f"{sp.group} track {sp.name!r} overlaps the training set or the other held-out group")


@lru_cache(maxsize=64)
def get_track(name: str) -> Track:
    """The registry track ``name`` (generated once, then cached).

    Raises:
        UnknownNameError: listing the valid names.
    """
    sp = SPECS.get(name)
    if sp is None:
        raise UnknownNameError(
            f"unknown track {name!r}; valid names: {', '.join(SPECS)} (or a TUM CSV path)"
        )
    if sp.seed is None:
        return oval_track(name=name)
    assert sp.turns is not None
    return generate_track(sp.seed, sp.direction, sp.turns, name=name)


def load_track(name_or_path: str | Path, scale: float = 1.0, bridges: bool = True) -> Track:
    """A registry name or a TUM CSV path, optionally scaled; ``bridges`` as in
    :func:`~mjrace.tracks.io.read_tum` (a flat file that crosses itself gets a bridge).

    A string that is not a registry name and does not look like a path (no ``.csv`` suffix, no
    path separator, not an existing file) raises :class:`UnknownNameError` listing valid names.
    """

    text = str(name_or_path)
    if text in SPECS:
        track = get_track(text)
        return track if scale == 1.0 else track.scaled(scale)
    path = Path(text)
    if path.suffix.lower() == ".csv" or path.exists() or "/" in text or "\\" in text:
        return read_tum(path, scale=scale, bridges=bridges)
    raise UnknownNameError(
        f"unknown track {text!r}; valid names: {', '.join(SPECS)} (or a TUM CSV path)"
    )
