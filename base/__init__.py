"""telemap: bilateral teleoperation with object-adaptive mapping over Zenoh.

Everything installs under this one namespace, in layers that import downwards only (a
test checks the import graph, ``tests/test_layers.py``)::

    4  telemap.cli                       the command line: demo, local, remote, router, view, ...
    3  telemap.local_site, .remote_site  what differs between the two site processes
    2  telemap.core                      the site core: tick, loop, safety, mappings, recording
    1  telemap.mapping, .protocol, .robot  the maths (numpy only), the wire, the robot
    0  telemap (errors, units, rate, signals)  no telemap imports at all

Layer 1 packages do not import each other. Each package's folder in the repository is
named after its layer (``base/`` holds this one; see the README's Layout table).

Importing this package is cheap: it loads only the error tree.
"""

from telemap.errors import ConfigError, TelemapError

__all__ = ["ConfigError", "TelemapError"]
__version__ = "0.1.0"
