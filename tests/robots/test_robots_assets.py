"""The hand assets ship with the package: every robot hand's URDF, the meshes it names and a
licence are in robots/assets; $CROSSHAND_ASSET_ROOT overrides the root; a test whose asset is
absent skips with the reason instead of erroring."""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from crosshand.core.errors import AssetError
from crosshand.core.paths import REPO_ROOT
from crosshand.robots.asset_paths import ASSET_ROOT_ENV, BUNDLED_ASSETS, asset_path, asset_root
from crosshand.robots.registry import get_description, robot_hand_uids


def test_default_root_is_the_bundled_folder(monkeypatch):
    monkeypatch.delenv(ASSET_ROOT_ENV, raising=False)
    assert asset_root() == BUNDLED_ASSETS
    assert BUNDLED_ASSETS.is_relative_to(REPO_ROOT / "robots")
    assert (BUNDLED_ASSETS / "PROVENANCE.md").is_file()


@pytest.mark.parametrize("uid", robot_hand_uids())
def test_every_robot_hand_has_its_urdf_meshes_and_licence(uid, monkeypatch):
    monkeypatch.delenv(ASSET_ROOT_ENV, raising=False)
    urdf = asset_path(get_description(uid).urdf)
    meshes = [m.get("filename") for m in ET.parse(urdf).getroot().iter("mesh")]
    assert meshes, f"{urdf} names no mesh"
    missing = [m for m in meshes if not (urdf.parent / m.removeprefix("package://")).is_file()]
    assert not missing, f"{uid}: meshes missing beside {urdf.name}: {missing[:3]}"
    folder = urdf.parent
    while folder.parent != BUNDLED_ASSETS:
        folder = folder.parent
    assert any(p.name.upper().startswith("LICENSE") for p in folder.iterdir()), f"{folder}: no licence file"


def test_override_root_must_exist(monkeypatch, tmp_path):
    monkeypatch.setenv(ASSET_ROOT_ENV, str(tmp_path / "nope"))
    with pytest.raises(AssetError, match=ASSET_ROOT_ENV):
        asset_root()
    monkeypatch.setenv(ASSET_ROOT_ENV, str(tmp_path))
    with pytest.raises(AssetError, match="asset file missing"):
        asset_path("ability/ability_hand_right.urdf")


def test_a_test_whose_asset_is_absent_skips_with_the_reason(tmp_path):
    test_file = tmp_path / "test_needs_ability.py"
    test_file.write_text("from crosshand.robots.registry import get_hand\n\n"
                         "def test_ability():\n    get_hand('ability').urdf_robot\n")
    env = dict(os.environ, **{ASSET_ROOT_ENV: str(tmp_path), "PYTHONPATH": str(REPO_ROOT / "tests")})
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                          "-p", "support.asset_skip", str(test_file)],
                         capture_output=True, text=True, cwd=tmp_path, env=env)
    assert "1 skipped" in out.stdout, out.stdout + out.stderr
    assert "hand asset absent" in out.stdout
