"""The one exception tree of telemap.

Every error the project raises on purpose derives from :class:`TelemapError`, so a caller
can catch all of them at once. Subclasses live next to the code that raises them
(``telemap.mapping.MappingError``, ``telemap.protocol.ProtocolError``,
``telemap.robot.RobotError``) and their messages carry the values needed to fix the problem.

This module imports nothing, so that ``mapping`` can depend on it and stay pure numpy.
"""


class TelemapError(Exception):
    """Root of all errors raised by telemap."""


class ConfigError(TelemapError, ValueError):
    """A configuration value (command line, scene file, experiment file) is invalid."""
