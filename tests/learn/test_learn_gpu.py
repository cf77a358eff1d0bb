"""The world model on CUDA: same neighbours, same predictions as on the CPU; AMP training runs."""
from __future__ import annotations

import pytest
import torch

from crosshand.learn.model import ParticleBatch, ParticleWorldModel, WorldModelConfig
from crosshand.learn.model.clusters import clusters_torch
from crosshand.learn.model.neighbors import radius_edges

pytestmark = pytest.mark.gpu


def _scene(B=4, no=200, nh=80):
    g = torch.Generator().manual_seed(0)
    obj = torch.rand(B * no, 3, generator=g) * 0.08
    hand = torch.rand(B * nh, 3, generator=g) * 0.08
    disp = torch.randn(B * nh, 3, generator=g) * 0.003
    return ParticleBatch(obj, torch.arange(B).repeat_interleave(no), hand, disp, torch.arange(B).repeat_interleave(nh), B)


def test_dense_cuda_neighbours_equal_cpu_kdtree():
    b = _scene()
    s, r = radius_edges(b.obj_pos, b.obj_batch, b.obj_pos, b.obj_batch, 0.012, None, same_set=True, backend="kdtree")
    bc = b.to("cuda")
    sc, rc = radius_edges(bc.obj_pos, bc.obj_batch, bc.obj_pos, bc.obj_batch, 0.012, None, same_set=True)
    assert set(zip(s.tolist(), r.tolist())) == set(zip(sc.cpu().tolist(), rc.cpu().tolist()))
    assert clusters_torch(bc.obj_pos, bc.obj_batch, 4, 8).cpu().tolist() == clusters_torch(b.obj_pos, b.obj_batch, 4, 8).tolist()


def test_cuda_prediction_matches_cpu_and_amp_trains():
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.manual_seed(0)
    m = ParticleWorldModel(WorldModelConfig(radius_object=0.012, radius_hand=0.015, max_neighbors=64, n_clusters=4, hidden=32))
    m.set_stats({"hand_disp_rms": 0.003, "object_disp_rms": 0.002})
    b = _scene()
    with torch.no_grad():
        cpu = m.predict_displacement(b)
        gpu = m.to("cuda").predict_displacement(b.to("cuda")).cpu()
    torch.testing.assert_close(gpu, cpu, atol=1e-6, rtol=1e-4)
    opt = torch.optim.AdamW(m.parameters(), 1e-3)
    bc = b.to("cuda")
    with torch.autocast("cuda", dtype=torch.bfloat16):
        loss = (m(bc).float() ** 2).mean()
    loss.backward()
    opt.step()
    assert torch.isfinite(loss)


def test_trainer_on_cuda_with_amp_and_checkpoint_loads_on_cpu(tmp_path):
    from crosshand.learn.checkpoint import load_world_model
    from crosshand.learn.data import DataConfig, SourceConfig
    from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
    from crosshand.learn.train.config import TrainConfig
    from crosshand.learn.train.trainer import train

    eps = pushing_episodes(10, seed=0, spec=PushingSpec(box_n=(3, 3, 2)))
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem")], val_fraction=0.3),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, n_clusters=2, hidden=32),
                      run_dir=str(tmp_path / "run"), device="cuda", amp=True, progress=False)
    cfg.optim.epochs, cfg.optim.steps_per_epoch = 2, 5
    cfg.eval.emd = False
    res = train(cfg, episodes_by_source=[eps])
    assert res.summary["device"].startswith("cuda") and res.eval["all"]["one_step_mse"]["n"] >= 1
    m = load_world_model(res.best_checkpoint, "cpu")
    assert next(m.parameters()).device.type == "cpu"
