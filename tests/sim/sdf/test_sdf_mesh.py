"""Mesh SDF baking (crosshand.sim.sdf.mesh_bake, warp). The Taichi sampler of baked grids: test_sdf_volumes.py."""
import numpy as np
import pytest
import trimesh

from crosshand.core.errors import AssetError, ConfigError
from crosshand.sim.sdf import mesh_bake
from crosshand.sim.sdf.mesh_bake import bake_mesh_sdf, repair_signs, sign_inconsistent

from support.sdf_shapes import HALF, R, box_sdf


def nodes(b):
    axes = [b.origin[k] + b.spacing * np.arange(b.shape[k]) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


@pytest.fixture(scope="module")
def box_bake(tmp_path_factory):
    m = trimesh.creation.box(extents=2 * HALF)
    return bake_mesh_sdf(m.vertices, m.faces, 0.004, cache_root=tmp_path_factory.mktemp("sdf"))


@pytest.fixture(scope="module")
def sphere_mesh():
    return trimesh.creation.icosphere(subdivisions=3, radius=R)


@pytest.fixture(scope="module")
def sphere_bake(sphere_mesh, tmp_path_factory):
    return bake_mesh_sdf(sphere_mesh.vertices, sphere_mesh.faces, 0.003, cache_root=tmp_path_factory.mktemp("sdf"))


def test_box_mesh_nodes_are_exact_distances_with_correct_sign(box_bake):
    b = box_bake
    ref = box_sdf(nodes(b))
    # closest-point distances are exact, and every sign is right (the bare pseudo-normal sign
    # flipped nodes on the box's mid-plane z = 0; the winding-number repair must catch them)
    np.testing.assert_allclose(b.values.ravel(), ref, atol=1e-6)
    far = np.abs(ref) > 1e-6
    assert np.array_equal(b.values.ravel()[far] < 0, ref[far] < 0)
    # padded box: every boundary node is at least pad = 3 spacing from the mesh
    assert np.all(b.origin <= -HALF - 3 * b.spacing + 1e-9) and np.all(b.upper >= HALF + 3 * b.spacing - 1e-9)


def test_sphere_mesh_sdf_close_to_analytic(sphere_bake, sphere_mesh):
    b = sphere_bake
    p = np.random.default_rng(0).uniform(-R - 2 * b.spacing, R + 2 * b.spacing, size=(5000, 3))
    ref = np.linalg.norm(p, axis=1) - R
    facet = R - np.linalg.norm(sphere_mesh.triangles_center, axis=1).min()  # inscribed-mesh sag
    err = np.abs(b.sample(p) - ref)
    band = np.abs(ref) < 2 * b.spacing  # where contact happens: smooth SDF, second-order accurate
    print(f"band max err {err[band].max() / b.spacing:.3f} h, all {err.max() / b.spacing:.3f} h, facet {facet / b.spacing:.3f} h")
    assert err[band].max() < facet + 0.1 * b.spacing
    assert err.max() < facet + 0.3 * b.spacing  # the kink at the centre costs trilinear ~0.25 h
    clear = np.abs(ref) > facet + 0.1 * b.spacing
    assert np.array_equal(b.sample(p)[clear] < 0, ref[clear] < 0)


def test_open_mesh_is_refused_unless_allowed(sphere_mesh, tmp_path):
    keep = np.ones(len(sphere_mesh.faces), bool)
    keep[:4] = False  # a small hole
    f = sphere_mesh.faces[keep]
    with pytest.raises(AssetError, match="not watertight.*allow_open=True"):
        bake_mesh_sdf(sphere_mesh.vertices, f, 0.004, name="holey", cache_root=tmp_path)
    b = bake_mesh_sdf(sphere_mesh.vertices, f, 0.004, allow_open=True, cache_root=tmp_path)
    g = nodes(b)
    ref = np.linalg.norm(g, axis=1) - R
    clear = np.abs(ref) > 2 * b.spacing
    assert np.array_equal(b.values.ravel()[clear] < 0, ref[clear] < 0)


@pytest.mark.parametrize("verts, faces, match", [
    (np.zeros((0, 3)), np.zeros((0, 3), int), "vertices must be a non-empty"),
    (np.eye(3), np.zeros((0, 3), int), "faces must be a non-empty"),
    (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]]), "NaN or inf"),
    (np.eye(3), np.array([[0, 1, 3]]), r"face indices must lie in \[0, 2\]"),
    (np.eye(3), np.array([[0.0, 1.0, 2.0]]), "integer indices"),
    (np.zeros((3, 3)), np.array([[0, 1, 2]]), "degenerate"),
])
def test_bad_meshes_give_clear_errors(verts, faces, match, tmp_path):
    with pytest.raises(AssetError, match=match):
        bake_mesh_sdf(verts, faces, 0.01, name="bad", cache_root=tmp_path)


def test_bad_spacing_and_pad(tmp_path):
    m = trimesh.creation.box()
    for kw, match in (({"spacing": 0.0}, "spacing must be a positive"), ({"spacing": 0.1, "pad": -1}, "pad must be"),
                      ({"spacing": 1e-4}, "exceeds")):
        with pytest.raises(ConfigError, match=match):
            bake_mesh_sdf(m.vertices, m.faces, cache_root=tmp_path, **kw)


def test_cache_hit_is_identical_and_changed_mesh_misses(tmp_path, monkeypatch):
    m = trimesh.creation.box(extents=(0.04, 0.03, 0.02))
    first = bake_mesh_sdf(m.vertices, m.faces, 0.005, cache_root=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1

    def no_bake(*a, **k):
        raise AssertionError("cache miss: the mesh was baked again")

    monkeypatch.setattr(mesh_bake, "_bake_with_warp", no_bake)
    hit = bake_mesh_sdf(m.vertices.copy(), m.faces.copy(), 0.005, cache_root=tmp_path)
    assert hit.key == first.key and hit.spacing == first.spacing
    assert np.array_equal(hit.values, first.values) and np.array_equal(hit.origin, first.origin)
    moved = m.vertices.copy()
    moved[0] += 1e-4
    with pytest.raises(AssertionError, match="cache miss"):
        bake_mesh_sdf(moved, m.faces, 0.005, cache_root=tmp_path)
    with pytest.raises(AssertionError, match="cache miss"):  # other spacing: another bake
        bake_mesh_sdf(m.vertices, m.faces, 0.004, cache_root=tmp_path)
    monkeypatch.undo()
    # a corrupt cache file is re-baked, not trusted
    path = next(tmp_path.glob("*.npz"))
    path.write_bytes(b"not a zip")
    again = bake_mesh_sdf(m.vertices, m.faces, 0.005, cache_root=tmp_path)
    assert np.array_equal(again.values, first.values)


def test_repair_signs_fixes_a_flipped_region():
    g = np.stack(np.meshgrid(*[np.arange(20) * 0.01] * 3, indexing="ij"), -1)
    truth = np.linalg.norm(g - 0.095, axis=-1) - 0.05  # sphere SDF on a 20^3 grid
    wrong = truth.copy()
    blob = np.linalg.norm(g - np.array([0.15, 0.15, 0.15]), axis=-1) < 0.03  # outside region, flipped
    wrong[blob] *= -1
    wrong[10, 10, 10] *= -1  # an isolated medial flip
    assert sign_inconsistent(wrong, 0.01).any() and not sign_inconsistent(truth, 0.01).any()
    calls = []

    def winding(flat):
        calls.append(len(flat))
        return truth.ravel()[flat]

    fixed = repair_signs(wrong, 0.01, winding)
    np.testing.assert_array_equal(fixed, truth)
    assert sum(calls) < truth.size / 4  # the expensive query ran on the wrong regions, not everywhere
