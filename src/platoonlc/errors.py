"""Domain exceptions of platoonlc.

Every error a user can cause by bad input derives from :class:`PlatoonLCError`, a
``ValueError``; the CLI turns it into a one-line message and exit status 2.
"""


class PlatoonLCError(ValueError):
    """Base class of all user-facing errors of platoonlc."""


class ConfigError(PlatoonLCError):
    """A configuration field is unknown, ill-typed or out of range."""


class SceneError(PlatoonLCError):
    """A scene is malformed (missing vehicles, overlapping cars, bad lanes)."""


class DataError(PlatoonLCError):
    """A trajectory data file cannot be read."""


class PlatoonLCWarning(UserWarning):
    """Something that runs but looks wrong; the CLI prints it as one line on stderr."""


class DataWarning(PlatoonLCWarning):
    """Input that is read but looks wrong (vehicles that overlap, speeds that look like
    metres); the CLI prints it as one line."""


class ConfigWarning(PlatoonLCWarning):
    """A configuration that is read but should change (a field under its old name)."""
