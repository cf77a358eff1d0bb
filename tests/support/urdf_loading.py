"""Load a generated hand's URDF into both consumers the project relies on."""
from __future__ import annotations

from pathlib import Path


def load_in_pk_and_sapien(urdf: str | Path):
    """(pytorch-kinematics chain in float64, its joint names, the SAPIEN scene, the fixed-root
    articulation) for one URDF file."""
    import pytorch_kinematics as pk
    import sapien
    import torch

    chain = pk.build_chain_from_urdf(Path(urdf).read_bytes()).to(dtype=torch.float64)
    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    return chain, chain.get_joint_parameter_names(), scene, loader.load(str(urdf))


def worst_fk_gap(chain, names, art, rng, n_configs: int) -> float:
    """Largest link-position difference [m] between SAPIEN and pytorch-kinematics over `n_configs`
    random joint configurations inside SAPIEN's limits (link poses relative to the root link)."""
    import numpy as np
    import torch

    sj = [j.name for j in art.active_joints]
    lim = np.array([j.limit[0] for j in art.active_joints])
    worst = 0.0
    for _ in range(n_configs):
        art.set_qpos(rng.uniform(lim[:, 0], lim[:, 1]).astype(np.float32))
        qd = dict(zip(sj, art.qpos.astype(np.float64)))
        fk = chain.forward_kinematics(torch.tensor([[qd[n] for n in names]], dtype=torch.float64))
        base = art.links[0].entity_pose.inv()
        for link in art.links:
            p = (base * link.entity_pose).p
            worst = max(worst, float(np.abs(fk[link.name].get_matrix()[0, :3, 3].numpy() - p).max()))
    return worst
