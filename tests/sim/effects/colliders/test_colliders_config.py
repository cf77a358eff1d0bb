"""Collider configs: YAML decoding, validation errors, engine reuse (no kernel is compiled here)."""
import math

import numpy as np
import pytest
import trimesh

from crosshand.core.config import decode_config
from crosshand.core.errors import AssetError, ConfigError

YAML_EFFECTS = {
    "gravity": {"type": "gravity"},
    "tools": {"type": "colliders", "skin": 0.004, "shapes": [
        {"kind": "plane", "name": "table", "mu": 0.3},
        {"kind": "box", "name": "plate", "half_extents": [0.05, 0.05, 0.01], "position": [0.1, 0.1, 0.2]},
        {"kind": "capsule", "name": "finger", "radius": 0.01, "half_length": 0.02, "mu": math.inf},
    ]},
}


def test_yaml_scene_decodes_to_colliders():
    from crosshand.sim.effects.colliders import Colliders, ShapeSpec
    from crosshand.sim.mpm.config import SolverConfig

    cfg = decode_config(SolverConfig, {"effects": YAML_EFFECTS})
    tools = cfg.effects["tools"]
    assert isinstance(tools, Colliders) and all(isinstance(s, ShapeSpec) for s in tools.shapes)
    assert tools.names == ["table", "plate", "finger"] and tools.skin == 0.004
    assert math.isinf(tools.shapes[2].mu) and tools.shapes[1].position == (0.1, 0.1, 0.2)


@pytest.mark.parametrize("shape, match", [
    ({"kind": "box", "half_extents": [0.1, 0.0, 0.1]}, r"half_extents must be 3 positive"),
    ({"kind": "box"}, r"half_extents must be 3 positive"),
    ({"kind": "sphere", "radius": -1.0}, r"radius must be a positive"),
    ({"kind": "capsule", "radius": 0.01}, r"half_length must be a positive"),
    ({"kind": "torus"}, r"unknown kind 'torus'; known kinds: plane, box, sphere, capsule, cylinder, mesh"),
    ({"kind": "mesh"}, r"a mesh shape needs `mesh`"),
    ({"kind": "sphere", "radius": 0.1, "mu": -0.5}, r"mu must be >= 0"),
    ({"kind": "sphere", "radius": 0.1, "position": [0.0, math.nan, 0.0]}, r"pose has a NaN or inf"),
    ({"kind": "sphere", "radius": 0.1, "quaternion": [0.0, 0.0, 0.0, 0.0]}, r"quaternion has zero norm"),
])
def test_bad_shapes_name_the_shape_and_the_quantity(shape, match):
    # (through decode_config the same ConfigError arrives wrapped in draccus' ParsingError; see the
    # colliders README, "Known gaps")
    from crosshand.sim.effects.colliders import Colliders

    with pytest.raises(ConfigError, match=r"shapes\[1\] \(\w+ 'bad'\): " + match):
        Colliders(shapes=[{"kind": "plane"}, {"name": "bad", **shape}])


def test_empty_and_duplicate_shape_sets_are_refused():
    from crosshand.sim.effects.colliders import Colliders, ShapeSpec

    with pytest.raises(ConfigError, match="`shapes` is empty"):
        Colliders(shapes=[])
    with pytest.raises(ConfigError, match=r"unique, repeated: \['a'\]"):
        Colliders(shapes=[ShapeSpec(kind="plane", name="a"), ShapeSpec(kind="sphere", radius=0.1, name="a")])


def _info(batch=2):
    from crosshand.sim.params import ModelInfo

    return ModelInfo(batch=batch, dx=0.01, lo=(0.0, 0.0, 0.0), res=(8, 8, 8), padding=1, dt=1e-4)


def test_open_or_missing_mesh_fails_at_build_with_the_shape_named(ti_backend, tmp_path):
    from crosshand.sim.effects.colliders import Colliders, ShapeSpec

    m = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    holey = ShapeSpec.from_arrays(m.vertices, m.faces[3:], name="holey")
    with pytest.raises(AssetError, match=r"not watertight.*holey|holey.*not watertight"):
        Colliders(shapes=[holey]).build("hand", _info())
    with pytest.raises(AssetError, match="mesh file missing"):
        Colliders(shapes=[ShapeSpec(kind="mesh", name="gone", mesh=str(tmp_path / "gone.obj"))]).build("hand", _info())
    empty = tmp_path / "empty.npz"
    np.savez(empty, vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), int))
    with pytest.raises(AssetError, match="non-empty"):
        Colliders(shapes=[ShapeSpec(kind="mesh", name="empty", mesh=str(empty))]).build("hand", _info())


def test_collider_faster_than_the_cfl_limit_is_refused(ti_backend):
    from crosshand.core.errors import StabilityError
    from crosshand.sim.effects.colliders import Colliders, ShapeSpec

    col = Colliders(shapes=[ShapeSpec(kind="sphere", name="ball", radius=0.02)])
    col.build("tools", _info())
    col.set_velocity((0.0, 0.0, -40.0), scenes=1)  # 40 m/s * 1e-4 s = 0.4 dx per substep: allowed
    col.begin_step(10, 1e-4)
    col.set_velocity((0.0, 0.0, -60.0), scenes=1)  # 0.6 dx per substep
    with pytest.raises(StabilityError, match=r"scene 1.*0\.6 dx per substep > max_cfl = 0\.5"):
        col.begin_step(10, 1e-4)


def test_same_static_model_reuses_the_engine_with_the_new_initial_poses(ti_backend):
    from crosshand.sim.effects import Gravity
    from crosshand.sim.effects.colliders import Colliders, ShapeSpec
    from crosshand.sim.mpm.config import GridConfig, SolverConfig
    from crosshand.sim.mpm.solver import Solver

    def cfg(z, mu):
        shapes = [ShapeSpec(kind="box", name="plate", half_extents=(0.02, 0.02, 0.01), position=(0.05, 0.05, z), mu=mu)]
        return SolverConfig(grid=GridConfig(res=(12, 12, 12), dx=0.01), dt=1e-4,
                            effects={"gravity": Gravity(), "tools": Colliders(shapes=shapes)})

    first = Solver(cfg(0.03, 0.5), batch=2, n_particles=8)
    first.effects["tools"].set_pose((0.0, 0.0, 0.0))
    first.close()
    second = Solver(cfg(0.07, np.inf), batch=2, n_particles=8)
    assert second.reused_engine
    tools = second.effects["tools"]
    p, q = tools.pose()
    np.testing.assert_array_equal(p, np.broadcast_to([0.05, 0.05, 0.07], (2, 1, 3)))
    assert np.all(np.isinf(tools.friction())) and tools.reaction_window == 0.0
    assert np.all(tools.reaction_impulse()[0] == 0.0)
    # another shape size is another static model: no reuse
    other = cfg(0.07, 0.5)
    other.effects["tools"].shapes[0].half_extents = (0.03, 0.02, 0.01)
    assert not Solver(other, batch=2, n_particles=8).reused_engine
