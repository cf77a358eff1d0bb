"""Where hand assets (URDFs, meshes) live.

They ship with the package under `robots/assets/` (licences and provenance in
`robots/assets/PROVENANCE.md`); `$CROSSHAND_ASSET_ROOT` overrides the whole root, e.g. to use
hands of one's own or a finer mesh set.
"""
from __future__ import annotations

import os
from pathlib import Path

from crosshand.core.errors import AssetError

ASSET_ROOT_ENV = "CROSSHAND_ASSET_ROOT"
BUNDLED_ASSETS = Path(__file__).resolve().parent / "assets"


def asset_root() -> Path:
    """The asset root: $CROSSHAND_ASSET_ROOT when set, else the bundled `robots/assets`."""
    env = os.environ.get(ASSET_ROOT_ENV)
    if env:
        root = Path(env).expanduser()
        if not root.is_dir():
            raise AssetError(f"${ASSET_ROOT_ENV}={env} is not a directory")
        return root
    if not BUNDLED_ASSETS.is_dir():
        raise AssetError(f"hand assets not found at {BUNDLED_ASSETS} (an incomplete install?); "
                         f"set ${ASSET_ROOT_ENV} to a folder holding the hand URDFs")
    return BUNDLED_ASSETS


def asset_path(relative: str | os.PathLike) -> Path:
    """Absolute path of an asset file under the asset root; the error names the variable and file."""
    p = Path(relative)
    if not p.is_absolute():
        p = asset_root() / p
    if not p.exists():
        raise AssetError(f"asset file missing: {p} (asset root: ${ASSET_ROOT_ENV} or the bundled "
                         f"robots/assets)")
    return p
