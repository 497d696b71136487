"""Exception types of mjrace.

Every error that bad user input can cause is a subclass of :class:`MjraceError`, so that the CLI
can print one clean line and exit with status 2, and a Python caller can catch one type.
"""

from __future__ import annotations


class MjraceError(Exception):
    """Base class of every error mjrace raises for bad input or an impossible request."""


class TrackError(MjraceError, ValueError):
    """A track file or track geometry is invalid (names the file/line or the place along s)."""


class CarConfigError(MjraceError, ValueError):
    """A vehicle parameter file or value is invalid (names the file and the field)."""


class ConfigError(MjraceError, ValueError):
    """A configuration file or value is invalid (names the file and the key)."""


class RacelineError(MjraceError, ValueError):
    """The racing line cannot be computed (names the place along the track)."""


class UnknownNameError(MjraceError, KeyError):
    """An unknown registry name (track, car, agent, method); the message lists the valid ones."""

    def __str__(self) -> str:  # KeyError quotes its message; we want it plain.
        return str(self.args[0]) if self.args else ""


class RenderError(MjraceError, RuntimeError):
    """Rendering is impossible here (no OpenGL context); the message says what to set."""
