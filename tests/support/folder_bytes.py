"""Every file under a folder with its bytes: what a refused run must leave exactly as it was."""
from __future__ import annotations

from pathlib import Path


def folder_bytes(root: Path) -> dict[Path, bytes]:
    """{path relative to root: bytes} of every file under root (the empty dict for no files)."""
    return {p.relative_to(root): p.read_bytes() for p in sorted(Path(root).rglob("*")) if p.is_file()}
