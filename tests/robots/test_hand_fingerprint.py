"""The digest of a hand model (robots/fingerprint.py): it changes with anything that defines the
hand (description, URDF, mesh bytes) and with nothing else (where the asset root lies)."""
from __future__ import annotations

import copy
import shutil

from crosshand.robots.asset_paths import ASSET_ROOT_ENV, asset_root
from crosshand.robots.fingerprint import description_digest, hand_digest
from crosshand.robots.registry import get_description


def test_digest_follows_the_description_and_the_files(tmp_path, monkeypatch):
    desc = get_description("ability")
    base = description_digest(desc)
    assert description_digest(copy.deepcopy(desc)) == base  # a pure function of content
    moved = copy.deepcopy(desc)
    moved.rest_pose = {**moved.rest_pose, moved.joints[0]: 0.1}
    assert description_digest(moved) != base  # a new rest pose is another hand model

    # the same files under another asset root: the same hand
    root = tmp_path / "assets"
    shutil.copytree(asset_root(), root)
    monkeypatch.setenv(ASSET_ROOT_ENV, str(root))
    assert hand_digest("ability") == base
    # one mesh re-exported: another hand model
    urdf = root / desc.urdf
    mesh = next(p for p in sorted(urdf.parent.rglob("*")) if p.suffix.lower() in (".obj", ".stl", ".ply"))
    mesh.write_bytes(mesh.read_bytes() + b"\n")
    assert hand_digest("ability") != base


def test_generated_hands_have_stable_digests():
    """A generator rebuilds its hand for the same argument: the digest does not depend on the run."""
    assert hand_digest("procedural/3") == hand_digest("procedural/3")
    assert hand_digest("procedural/3") != hand_digest("procedural/4")
