"""Tracks: centerline geometry, procedural generation, real-track import, MJCF road and walls."""

from mjrace.tracks.track import Track, TrackSampling

__all__ = ["Track", "TrackSampling"]
