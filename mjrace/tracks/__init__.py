"""Tracks: centerline geometry, procedural generation, real-track import, MJCF road and walls.

Heavy submodules (MuJoCo, matplotlib) are not imported here; use ``mjrace.tracks.mjcf`` and
``mjrace.tracks.plot`` directly.
"""

from mjrace.tracks.generator import GeneratorConfig, generate_track
from mjrace.tracks.io import read_tum, write_tum
from mjrace.tracks.registry import get_track, load_track, track_names
from mjrace.tracks.track import Track, TrackSampling
from mjrace.tracks.validate import validate_track

__all__ = [
    "GeneratorConfig",
    "Track",
    "TrackSampling",
    "generate_track",
    "get_track",
    "load_track",
    "read_tum",
    "track_names",
    "validate_track",
    "write_tum",
]
