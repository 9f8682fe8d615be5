"""Where a site's recording goes, and the one check that a viewer can be spawned here."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from telemap.display import has_display
from telemap.errors import ConfigError


def require_viewer_display(connect_with: str) -> None:
    """Refuse to spawn a Rerun viewer where no display is reachable.

    Args:
        connect_with: How the caller's user streams to a viewer elsewhere instead, for
            the message (``--connect-viewer URL`` for a site, ``--connect URL`` for the
            demo, ...).

    Raises:
        ConfigError: No display; the message names both ways to do without one.
    """
    if not has_display():
        raise ConfigError(
            f"--spawn-viewer needs a display; stream to a viewer elsewhere with "
            f"{connect_with}, or open the recording later with telemap view"
        )


@dataclass(frozen=True)
class RecordingConfig:
    """Where a site's recording goes.

    Attributes:
        run_id: Recording id shared by both sites of one run.
        path: ``.rrd`` file to write, or None.
        connect_url: gRPC URL of a running viewer to stream to, or None.
        spawn_viewer: Start a native viewer (needs a display; refused without one).
        flush_period_s: How often buffered samples are sent, in [s].
        capacity: Rows a buffer holds before it is flushed early.
    """

    run_id: str
    path: Path | None = None
    connect_url: str | None = None
    spawn_viewer: bool = False
    flush_period_s: float = 0.5
    capacity: int = 512

    def __post_init__(self) -> None:
        if not self.run_id:
            raise ConfigError("recording: run_id must not be empty")
        if not (0.0 < self.flush_period_s <= 10.0):
            raise ConfigError(f"recording: flush period {self.flush_period_s} s not in (0, 10]")
        if self.capacity < 2:
            raise ConfigError(f"recording: capacity {self.capacity} must be at least 2")
        if self.spawn_viewer:
            require_viewer_display("a gRPC URL (connect_url)")

    @property
    def enabled(self) -> bool:
        """Whether anything will be recorded."""
        return self.path is not None or self.connect_url is not None or self.spawn_viewer
