"""telemap: bilateral teleoperation with object-adaptive mapping over Zenoh.

The distribution has six top-level packages, each with one job:

- ``mapping``: the workspace mappings (pure numpy, no I/O).
- ``protocol``: messages, codec, Zenoh transport, latency injection, link statistics.
- ``robot``: the robot model, the impedance law, simulated scenes and the virtual operator.
- ``local_site`` / ``remote_site``: the two processes.
- ``telemap``: the command line, timing, recording and the pieces both sites share.

Importing this package is cheap: it loads only the error tree.
"""

from telemap.errors import ConfigError, TelemapError

__all__ = ["ConfigError", "TelemapError"]
__version__ = "0.1.0"
