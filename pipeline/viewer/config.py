"""The ``view`` group: where the browser viewer listens and what it draws (non-semantic: no stage reads it)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ViewConfig:
    host: str = "127.0.0.1"       # listen address; 0.0.0.0 only with share=true
    port: int = 8080               # 0 = a free port
    share: bool = False            # listen on every interface (0.0.0.0) and print the LAN address
    max_gaussians: int = 400000    # splats sent to the browser (highest opacity first)
    frustum_scale: float = 0.15    # keyframe frustum size, metres
    frustum_every: int = 1         # draw every n-th mapped (key)frame
    entry_radius_m: float = 0.06   # memory-entry marker radius, metres
    marker_radius_m: float = 0.12  # top-k marker radius, metres
    n_labels: int = 3              # nearest text labels listed for a picked entry
    n_thumbnails: int = 3          # mask crops shown for a picked entry
    thumbnail_px: int = 96         # thumbnail size, pixels
    disc_segments: int = 48        # polygon segments of a success disc
    nav_fps: float = 10.0          # navigation playback: agent steps per second
    serve_seconds: float = 0.0     # > 0: stop after this many seconds (scripts, benchmarks); 0 = until Ctrl-C


def validate_view(cfg) -> None:
    """One-line errors for impossible view values."""
    from pipeline.errors import UserError

    if not 0 <= int(cfg.port) <= 65535:
        raise UserError(f"view.port={cfg.port}: use 0 (a free port) or 1-65535")
    if str(cfg.host) not in ("127.0.0.1", "localhost", "::1") and not bool(cfg.share):
        raise UserError(f"view.host={cfg.host} exposes the viewer beyond this machine; add view.share=true to confirm")
    for k in ("max_gaussians", "frustum_every", "n_labels", "n_thumbnails", "thumbnail_px", "disc_segments"):
        if int(cfg[k]) < (0 if k in ("n_labels", "n_thumbnails") else 1):
            raise UserError(f"view.{k}={cfg[k]} must be positive")
    for k in ("frustum_scale", "entry_radius_m", "marker_radius_m", "nav_fps"):
        if float(cfg[k]) <= 0:
            raise UserError(f"view.{k}={cfg[k]} must be > 0" + (" (steps per second)" if k == "nav_fps" else " (metres)"))
