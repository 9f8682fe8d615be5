"""The error raised by every mapping: bad object sets, bad points, bad options."""

from telemap.errors import TelemapError


class MappingError(TelemapError, ValueError):
    """An object set, a point or an option given to a mapping is invalid.

    The message names the objects (by index) and the values involved, e.g. ``objects 2 and 4
    are in a different angular order around axis 0→1 in the remote workspace``.
    """
