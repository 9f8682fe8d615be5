"""The site core: what both site processes share.

A site process is, every tick (paper eq. 3, one side of it)::

    read robot state → freshest valid peer state → map it → impedance law → torques
    → publish own state (as read) → step the physics → buffer a recording sample

:class:`~telemap.core.tick.SiteCore` holds that skeleton and everything both sides need
(robot, controller, link, watchdog, engagement, mapping, recorder, statistics);
:class:`telemap.local_site.LocalSite` and :class:`telemap.remote_site.RemoteSite` add what
differs: which way the mapping is applied, who owns the chart centre, the operator on one
side and the perceived, moving objects and the task on the other.
:func:`telemap.cli.runner.run_site` builds one from the command line, paces it at 1 kHz on
the monotonic clock, stops it on SIGINT/SIGTERM or after ``--duration``, closes the Zenoh
session, flushes the recording and writes ``<run-dir>/<site>.json``.

Modules: :mod:`~telemap.core.options` (validated options, command line),
:mod:`~telemap.core.tick` (:class:`~telemap.core.tick.SiteCore`: the tick and its hooks),
:mod:`~telemap.core.site_base` (what a site holds, built once, and its record: samples,
events, summary),
:mod:`~telemap.core.loop` (the paced loop and its timing figures),
:mod:`~telemap.core.summary` (tracking error, percentiles, ``<site>.json``),
:mod:`~telemap.core.grid_job` (the mapping's grid drawn live),
:mod:`~telemap.core.mappings` (the mapping a site applies), :mod:`~telemap.core.safety`
(watchdog, engagement) and :mod:`telemap.core.recording` (Rerun, off the loop's process).

Frames: every position of a site lives in the world frame of its own workspace; the
mapping is the only thing that moves a quantity from one workspace to the other.
"""
