"""Named sets of tracks for evaluations: the shipped tracks, freshly generated ones, folders of
TUM files, and lists of names.

:func:`track_set` turns a spec string into a list of :class:`TrackEntry`. A spec is a comma
list of items, each one of:

* ``shipped``: the registry's held-out and basic tracks (groups ``test``, ``val``, ``basic``)
  and every real circuit shipped as a TUM CSV in ``mjrace/assets/tracks`` (files whose name is
  a registry track are copies of it and are left out);
* ``generated:N`` or ``generated:N:seed=S``: ``N`` fresh tracks from
  :func:`~mjrace.tracks.generator.generate_track` from the seeds ``S .. S + N - 1``, seed ``s``
  of class :data:`GENERATED_CLASSES` ``[s % 4]`` (so the four (direction, turns) classes take
  turns, and a seed gives the same track in every set that holds it). The
  seeds must be held out from every registry group: at or above
  :data:`~mjrace.tracks.registry.TEST_SEED_BASE` (training and validation sets live below it)
  and none equal to a registry track's seed;
* ``dir:PATH``: every TUM centerline CSV in the folder ``PATH`` (sorted by name; the TUM
  database's ``*_raceline.csv`` files beside them are racing lines, not tracks, and are skipped);
* a registry group (``test``, ``val``, ``basic``, ``paper16``), a registry track name, or a TUM
  CSV file.

File tracks (``dir:``, CSV files and the shipped real circuits) are scaled by ``scale``;
registry and generated tracks are used as they are. Every track is loaded once here, so a bad
file or name fails before any race starts. Names are unique in a set (a track named twice is
kept once; two files with the same name from different folders are refused).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjrace.errors import ConfigError, MjraceError
from mjrace.resources import TRACKS_DIR
from mjrace.tracks.generator import DIRECTIONS, TURN_CLASSES, generate_track
from mjrace.tracks.io import read_tum, write_tum
from mjrace.tracks.registry import (
    GROUPS,
    SPECS,
    TEST_SEED_BASE,
    VAL_SEED_BASE,
    get_track,
    track_names,
)
from mjrace.tracks.track import Track

#: The (direction, turns) classes a ``generated:N`` set cycles through, in this order.
GENERATED_CLASSES: tuple[tuple[str, str], ...] = tuple(
    (d, t) for d in DIRECTIONS for t in TURN_CLASSES
)
#: Registry groups that ``shipped`` takes.
SHIPPED_GROUPS: tuple[str, ...] = ("test", "val", "basic")
#: Suffix of the TUM database's racing-line files, which ``dir:`` skips.
RACELINE_SUFFIX = "_raceline.csv"


@dataclass(frozen=True)
class TrackEntry:
    """One track of a set.

    Attributes:
        name: unique name in the set (the registry name, ``gen-{direction}-{turns}-{seed}``, or
            the file's stem).
        source: ``"registry"``, ``"generated"`` or ``"file"``.
        arg: what :func:`~mjrace.tracks.registry.load_track` takes: the registry name or the
            file's resolved path (``None`` for a generated track: :meth:`race_arg` writes it).
        scale: scale factor of a file track (1 for the others).
        track_class: ``"{direction}-{turns}"`` of a generated or registry track, ``"oval"``, or
            ``"file-{direction}"``.
        seed: generator seed (generated and registry tracks), else ``None``.
        digest: a hash of the track's geometry (points and widths), so that an evaluation that
            resumes can tell that a track of the same name is still the same track.
    """

    name: str
    source: str
    arg: str | None
    scale: float
    track_class: str
    seed: int | None
    digest: str

    def race_arg(self, folder: str | Path) -> str:
        """The string to race on (:class:`~mjrace.eval.race_runner.RaceSetup`'s ``track``): the
        registry name or file path; a generated track is written once as
        ``folder/{name}.csv`` (a TUM file that ``mjrace race --track`` takes as well)."""
        if self.arg is not None:
            return self.arg
        path = Path(folder) / f"{self.name}.csv"
        if not path.exists():
            tmp = path.with_name(path.name + ".tmp")
            write_tum(self.load(), tmp)
            tmp.replace(path)
        return str(path)

    def load(self) -> Track:
        """The :class:`Track` itself."""
        if self.source == "generated":
            assert self.seed is not None
            direction, turns = self.track_class.split("-")
            return generate_track(self.seed, direction, turns, name=self.name)
        assert self.arg is not None
        if self.source == "registry":
            return get_track(self.arg)
        return read_tum(self.arg, scale=self.scale)


def track_digest(track: Track) -> str:
    """A short hash of a track's points and widths (rounded to 1 um)."""
    wr, wl = track.widths_at_points
    data = np.round(np.concatenate([track.points.ravel(), wr, wl]), 6)
    return hashlib.sha1(data.tobytes()).hexdigest()[:12]


def _registry_entry(name: str) -> TrackEntry:
    sp = SPECS[name]
    cls = f"{sp.direction}-{sp.turns}" if sp.turns else name
    return TrackEntry(name, "registry", name, 1.0, cls, sp.seed, track_digest(get_track(name)))


def _file_entry(path: Path, scale: float, spec: str) -> TrackEntry:
    try:
        track = read_tum(path, scale=scale)
    except MjraceError as exc:
        raise ConfigError(f"track set {spec!r}: {exc}") from None
    return TrackEntry(path.stem, "file", str(path.resolve()), scale, f"file-{track.direction}",
                      None, track_digest(track))


def generated_seeds_problem(first: int, count: int) -> str | None:
    """Why the seeds ``first .. first + count - 1`` are not held out from the registry's groups
    (``None`` when they are)."""
    last = first + count - 1
    taken = sorted(sp.seed for sp in SPECS.values() if sp.seed is not None)
    free = max([TEST_SEED_BASE, *(s + 1 for s in taken if s >= TEST_SEED_BASE)])
    if first < VAL_SEED_BASE:
        return (f"seeds {first}..{last} overlap the training seeds (below {VAL_SEED_BASE}); "
                f"use seeds from {free} up")
    if first < TEST_SEED_BASE:
        return (f"seeds {first}..{last} overlap the validation seeds ({VAL_SEED_BASE}.."
                f"{TEST_SEED_BASE - 1}); use seeds from {free} up")
    hit = [n for n, sp in SPECS.items() if sp.seed is not None and first <= sp.seed <= last]
    if hit:
        return (f"seeds {first}..{last} include the seeds of registry tracks {', '.join(hit)}; "
                f"use seeds from {free} up")
    return None


def _generated(item: str, spec: str, default_seed: int) -> list[TrackEntry]:
    parts = item.split(":")
    usage = "generated:N or generated:N:seed=S"
    if len(parts) not in (2, 3):
        raise ConfigError(f"track set {spec!r}: {item!r} is not {usage}")
    try:
        count = int(parts[1])
    except ValueError:
        raise ConfigError(f"track set {spec!r}: the count in {item!r} is not an integer ({usage})") from None
    if count < 1:
        raise ConfigError(f"track set {spec!r}: the count in {item!r} must be >= 1")
    seed = default_seed
    if len(parts) == 3:
        key, _, value = parts[2].partition("=")
        if key.strip() != "seed":
            raise ConfigError(f"track set {spec!r}: unknown option {parts[2]!r} in {item!r} ({usage})")
        try:
            seed = int(value)
        except ValueError:
            raise ConfigError(f"track set {spec!r}: the seed in {item!r} is not an integer") from None
    problem = generated_seeds_problem(seed, count)
    if problem:
        raise ConfigError(f"track set {spec!r}: {problem}")
    out = []
    for s in range(seed, seed + count):
        direction, turns = GENERATED_CLASSES[s % len(GENERATED_CLASSES)]
        name = f"gen-{direction}-{turns}-{s}"
        try:
            digest = track_digest(generate_track(s, direction, turns, name=name))
        except MjraceError as exc:
            raise ConfigError(f"track set {spec!r}: {exc}") from None
        out.append(TrackEntry(name, "generated", None, 1.0, f"{direction}-{turns}", s, digest))
    return out


def _folder(item: str, spec: str, scale: float) -> list[TrackEntry]:
    folder = Path(item[len("dir:"):]).expanduser()
    if not folder.is_dir():
        raise ConfigError(f"track set {spec!r}: {str(folder)!r} is not a folder")
    files = sorted(p for p in folder.glob("*.csv") if not p.name.endswith(RACELINE_SUFFIX))
    if not files:
        raise ConfigError(f"track set {spec!r}: no TUM CSV files in {str(folder)!r}")
    return [_file_entry(p, scale, spec) for p in files]


def _shipped(spec: str, scale: float) -> list[TrackEntry]:
    out = [_registry_entry(n) for g in SHIPPED_GROUPS for n in track_names(g)]
    for p in sorted(TRACKS_DIR.glob("*.csv")):
        if p.stem not in SPECS and not p.name.endswith(RACELINE_SUFFIX):
            out.append(_file_entry(p, scale, spec))
    return out


def track_set(spec: str, scale: float = 1.0, generated_seed: int = 2000) -> list[TrackEntry]:
    """The tracks of ``spec`` (see the module docstring), in order.

    Args:
        spec: the track set, e.g. ``"shipped"``, ``"generated:50:seed=2000"``,
            ``"dir:../shared/tracks"``, ``"test-0,oval,my.csv"``.
        scale: scale factor of the file tracks.
        generated_seed: first seed of a ``generated:N`` item without ``seed=``.

    Raises:
        ConfigError: an empty or unknown item, a bad count or seed, seeds that overlap a
            registry group, a missing folder or an invalid file; the message names the spec.
    """
    if not (np.isfinite(scale) and scale > 0):
        raise ConfigError(f"track set {spec!r}: scale must be positive, got {scale}")
    items = [it.strip() for it in spec.split(",")]
    if not spec.strip() or any(not it for it in items):
        raise ConfigError(f"track set {spec!r}: empty item (give e.g. shipped, generated:50:seed=2000, "
                          "dir:FOLDER, a track name or a CSV file)")
    entries: list[TrackEntry] = []
    for item in items:
        if item == "shipped":
            entries += _shipped(spec, scale)
        elif item.startswith("generated:") or item == "generated":
            entries += _generated(item, spec, generated_seed)
        elif item.startswith("dir:"):
            entries += _folder(item, spec, scale)
        elif item in GROUPS:
            entries += [_registry_entry(n) for n in track_names(item)]
        elif item in SPECS:
            entries.append(_registry_entry(item))
        elif item.lower().endswith(".csv") or Path(item).is_file():
            entries.append(_file_entry(Path(item).expanduser(), scale, spec))
        else:
            raise ConfigError(
                f"track set {spec!r}: unknown item {item!r}; give shipped, generated:N[:seed=S], "
                f"dir:FOLDER, a registry group ({', '.join(GROUPS)}), a track name "
                f"({', '.join(SPECS)}) or a TUM CSV file")
    seen: dict[str, TrackEntry] = {}
    for e in entries:
        old = seen.get(e.name)
        if old is None:
            seen[e.name] = e
        elif old.digest != e.digest:
            raise ConfigError(f"track set {spec!r}: two different tracks are named {e.name!r} "
                              f"({old.arg or old.source} and {e.arg or e.source})")
    return list(seen.values())
