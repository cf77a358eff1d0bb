"""Where the checkout's configs and the derived-data cache live.

`REPO_ROOT` is the checkout holding `configs/` (the package is installed editable from it, or the
checkout is on sys.path); `$CROSSHAND_REPO_ROOT` names it where the package was installed as a copy.
Derived data (surface particles, convex pieces, baked SDFs, generated hands) is cached under
`$CROSSHAND_CACHE` (default `~/.cache/crosshand`), keyed by content hash. Hand assets are the
robots package's business (`crosshand.robots.asset_paths`).
"""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(os.environ.get("CROSSHAND_REPO_ROOT") or Path(__file__).resolve().parents[2])
CACHE_ENV = "CROSSHAND_CACHE"


def cache_dir() -> Path:
    """Derived-data cache: $CROSSHAND_CACHE or ~/.cache/crosshand (created on first use)."""
    d = Path(os.environ.get(CACHE_ENV, Path.home() / ".cache" / "crosshand")).expanduser().resolve()
    d.mkdir(parents=True, exist_ok=True)
    return d
