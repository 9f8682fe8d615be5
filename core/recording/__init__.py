"""Rerun recording for the sites, built so that recording never costs the control loop.

A single ``rr.log`` call costs ~50–100 µs and a ``send_columns`` call a few hundred, far
too much for a 1 kHz loop that also controls a robot. So the loop only writes numbers into
preallocated column buffers (:meth:`Recorder.sample`, a few array stores); every
``flush_period_s`` the filled rows are queued, and a sender thread pipes them to a writer
**process** (SCHED_BATCH, nice +10) that owns the Rerun stream and sends them with ``send_columns``
(one call per entity, all rows at once). Rare things (events, object sets) take the same
way. Rerun's Python work thus takes neither the loop's GIL nor, on a contended CPU, its
core.

Both sites log into **one** recording: they share the recording id (the run id), each
writes its own ``<site>.rrd``, and the viewer merges files with the same id.

Entity layout (``<site>`` is ``local`` or ``remote``; 3D entities are in the world frame of
that site's workspace):

- ``<site>/world/ee/trajectory``: the end-effector path, as line-strip segments, one per
  flush; the blueprint shows them over all time, so the strip grows.
- ``<site>/world/ee/pose``: the current end-effector pose (Transform3D with axes).
- ``<site>/world/target``: the mapped peer state this site tracks.
- ``<site>/panda/visual_geometries/...``: the robot's meshes (static, from the URDF the model
  is built from), in the frames ``<site>/panda_link0`` ... (``<site>/tf_static``: the fixed
  joints; ``<site>/robot_base``: the base pose in the workspace);
  ``<site>/tf/<joint>``: one transform per moving joint and row (7 arm joints from the
  measured q, both fingers from the gripper opening). :mod:`~telemap.core.recording.draw`
  says why each site needs its own prefixes.
- ``<site>/world/scene/<id>``: the objects as what they are (cups, balls and their boards,
  the container, valve handles on their stands, the table), in the scene file's colours;
  the moving ones (balls, boards, valve handles) with a transform per row.
- ``<site>/world/objects``: the landmarks of the workspace (small points with labels).
- ``<site>/world/grid``: the mapping's reshaped grid (static).
- ``plots/<name>/<site>``: time series (tracking error, coupling force, latency, …), shown
  in tabs.
- ``events/<site>``: link and safety events as text logs.

Timelines: ``sim_time`` (the site's simulated or robot time) and ``wall_time``.

Modules: :mod:`~telemap.core.recording.config` (where a recording goes, the display check),
:mod:`~telemap.core.recording.recorder` (the loop's side),
:mod:`~telemap.core.recording.scene` (what is drawn of a workspace; the bodies sampled),
:mod:`~telemap.core.recording.draw` (the writer's drawing of robot and objects),
:mod:`~telemap.core.recording.writer` (the writer process: Rerun calls, blueprint),
:mod:`~telemap.core.recording.readback` (reading a ``.rrd`` back).
"""

from telemap.core.recording.config import RecordingConfig, has_display, require_viewer_display
from telemap.core.recording.readback import (
    read_entities,
    read_scalars,
    read_series,
    read_static,
)
from telemap.core.recording.recorder import Recorder, log_static_setup
from telemap.core.recording.scene import SceneSpec

__all__ = [
    "Recorder",
    "RecordingConfig",
    "SceneSpec",
    "has_display",
    "log_static_setup",
    "read_entities",
    "read_scalars",
    "read_series",
    "read_static",
    "require_viewer_display",
]
