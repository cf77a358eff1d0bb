"""Graph network, particle wrapper, neighbour search and clusters."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.learn.model import Graph, GraphNetConfig, ParticleBatch, ParticleWorldModel, PropagationNetwork, WorldModelConfig
from crosshand.learn.model.clusters import clusters_numpy, clusters_torch, fps_numpy, fps_torch
from crosshand.learn.model.neighbors import all_pairs_within, radius_edges


def _scene(B=3, no=(50, 37, 64), nh=(20, 12, 16), seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    no, nh = no[:B], nh[:B]
    obj = torch.rand(sum(no), 3, generator=g, dtype=dtype) * 0.08
    hand = torch.rand(sum(nh), 3, generator=g, dtype=dtype) * 0.08
    disp = torch.randn(sum(nh), 3, generator=g, dtype=dtype) * 0.004
    ob = torch.repeat_interleave(torch.arange(B), torch.tensor(no))
    hb = torch.repeat_interleave(torch.arange(B), torch.tensor(nh))
    return ParticleBatch(obj, ob, hand, disp, hb, B)


def _model(**kw):
    torch.manual_seed(0)
    cfg = WorldModelConfig(radius_object=0.03, radius_hand=0.03, max_neighbors=8, n_clusters=4, hidden=32, **kw)
    m = ParticleWorldModel(cfg).double()
    m.set_stats({"hand_disp_rms": 0.004, "object_disp_rms": 0.002})
    # make the decoder's output non-trivial so equalities are not 0 == 0
    return m.eval()


def _brute_pairs(q, qb, r, rb, radius, same):
    d = torch.cdist(q, r)
    ok = (d <= radius) & (qb[:, None] == rb[None, :])
    if same:
        ok &= ~torch.eye(len(q), dtype=torch.bool)
    i, j = torch.nonzero(ok, as_tuple=True)
    return set(zip(j.tolist(), i.tolist()))


@pytest.mark.parametrize("backend", ["kdtree", "dense"])
def test_radius_edges_match_brute_force(backend):
    b = _scene()
    for same, (q, qb, r, rb) in ((True, (b.obj_pos, b.obj_batch, b.obj_pos, b.obj_batch)),
                                 (False, (b.obj_pos, b.obj_batch, b.hand_pos, b.hand_batch))):
        s, t = radius_edges(q, qb, r, rb, 0.025, None, same_set=same, backend=backend)
        got = set(zip(s.tolist(), t.tolist()))
        assert got == _brute_pairs(q, qb, r, rb, 0.025, same)
        assert len(got) > 50  # the radius really connects points


@pytest.mark.parametrize("backend", ["kdtree", "dense"])
def test_radius_edges_cap_keeps_nearest(backend):
    b = _scene()
    k = 3
    s, t = radius_edges(b.obj_pos, b.obj_batch, b.obj_pos, b.obj_batch, 0.04, k, same_set=True, backend=backend)
    deg = torch.bincount(t, minlength=len(b.obj_pos))
    assert int(deg.max()) == k
    d = torch.cdist(b.obj_pos, b.obj_pos).fill_diagonal_(float("inf"))
    d[b.obj_batch[:, None] != b.obj_batch[None, :]] = float("inf")
    kth = torch.sort(d, 1).values[:, k - 1]
    # every kept neighbour is among the k nearest of its receiver
    assert bool(((b.obj_pos[s] - b.obj_pos[t]).norm(dim=1) <= kth[t] + 1e-12).all())


def test_all_pairs_within_groups():
    s, r = all_pairs_within(torch.tensor([0, 0, 1, 1, 1, 3]), 4)
    assert sorted(zip(s.tolist(), r.tolist())) == [(0, 1), (1, 0), (2, 3), (2, 4), (3, 2), (3, 4), (4, 2), (4, 3)]


def test_fps_numpy_and_torch_agree_and_spread():
    rng = np.random.default_rng(1)
    clouds = [rng.random((n, 3)) for n in (40, 25, 60)]
    P = torch.zeros(3, 60, 3)
    valid = torch.zeros(3, 60, dtype=torch.bool)
    for i, c in enumerate(clouds):
        P[i, :len(c)] = torch.tensor(c, dtype=torch.float32)
        valid[i, :len(c)] = True
    idx_t = fps_torch(P, valid, 6)
    for i, c in enumerate(clouds):
        idx = fps_numpy(c, 6)
        assert idx.tolist() == idx_t[i].tolist()
        # farthest point property: each new centre maximises the distance to the previous ones
        for k in range(1, 6):
            chosen = c[idx[:k]]
            dmin = np.min(np.linalg.norm(c[:, None] - chosen[None], axis=2), axis=1)
            assert np.isclose(dmin[idx[k]], dmin.max(), rtol=1e-5)
    labels_np = np.concatenate([clusters_numpy(c, 6) for c in clouds])
    pos = torch.tensor(np.concatenate(clouds), dtype=torch.float32)
    batch = torch.repeat_interleave(torch.arange(3), torch.tensor([40, 25, 60]))
    assert clusters_torch(pos, batch, 3, 6).tolist() == labels_np.tolist()


def test_prediction_invariant_to_translating_the_scene():
    m = _model()
    b = _scene()
    y = m.predict_displacement(b)
    shift = torch.tensor([0.7, -1.3, 0.4], dtype=torch.float64)
    y2 = m.predict_displacement(b.replace(obj_pos=b.obj_pos + shift, hand_pos=b.hand_pos + shift))
    assert float(y.detach().abs().max()) > 1e-4
    torch.testing.assert_close(y, y2, atol=1e-9, rtol=1e-7)


def test_floor_feature_breaks_z_translation_only():
    m = _model(floor_feature=True)
    b = _scene()
    b = b.replace(obj_pos=b.obj_pos + torch.tensor([0, 0, 0.0], dtype=torch.float64))
    y = m.predict_displacement(b)
    sxy = torch.tensor([0.5, 0.2, 0.0], dtype=torch.float64)
    torch.testing.assert_close(y, m.predict_displacement(b.replace(obj_pos=b.obj_pos + sxy, hand_pos=b.hand_pos + sxy)))
    sz = torch.tensor([0.0, 0.0, 0.01], dtype=torch.float64)
    assert not torch.allclose(y, m.predict_displacement(b.replace(obj_pos=b.obj_pos + sz, hand_pos=b.hand_pos + sz)))


def test_permuting_particles_permutes_prediction():
    m = _model()
    b = _scene()
    y = m.predict_displacement(b)
    g = torch.Generator().manual_seed(3)
    counts = torch.bincount(b.obj_batch).tolist()
    starts = np.cumsum([0] + counts[:-1])
    perm = torch.cat([torch.randperm(n, generator=g) + s for n, s in zip(counts, starts)])
    hperm = torch.cat([torch.randperm(n, generator=g) + s
                       for n, s in zip(torch.bincount(b.hand_batch).tolist(), np.cumsum([0] + torch.bincount(b.hand_batch).tolist()[:-1]))])
    y2 = m.predict_displacement(b.replace(obj_pos=b.obj_pos[perm], hand_pos=b.hand_pos[hperm], hand_disp=b.hand_disp[hperm]))
    torch.testing.assert_close(y[perm], y2, atol=1e-10, rtol=1e-8)


def test_batched_equals_one_scene_at_a_time():
    m = _model()
    b = _scene()
    y = m.predict_displacement(b)
    for i in range(b.num_graphs):
        oi, hi = b.obj_batch == i, b.hand_batch == i
        single = ParticleBatch(b.obj_pos[oi], torch.zeros(int(oi.sum()), dtype=torch.long), b.hand_pos[hi], b.hand_disp[hi],
                               torch.zeros(int(hi.sum()), dtype=torch.long), 1)
        torch.testing.assert_close(m.predict_displacement(single), y[oi])


def test_hand_far_away_has_no_effect_beyond_radius():
    """Locality: hand particles further than radius_hand from every object particle change nothing."""
    m = _model()
    b = _scene(B=1)
    far = b.replace(hand_pos=b.hand_pos + torch.tensor([1.0, 0, 0], dtype=torch.float64))
    more = far.replace(hand_disp=far.hand_disp * 5)
    torch.testing.assert_close(m.predict_displacement(far), m.predict_displacement(more))
    assert not torch.allclose(m.predict_displacement(b), m.predict_displacement(b.replace(hand_disp=b.hand_disp * 5)))


def test_hierarchy_carries_effects_beyond_the_propagation_range():
    """With 1 leaf step a hand can only reach particles within one hop; the cluster stage reaches further."""
    def chain_response(hierarchical):
        torch.manual_seed(0)
        cfg = WorldModelConfig(radius_object=0.011, radius_hand=0.011, max_neighbors=4, n_clusters=1, hidden=16,
                               pre_steps=1, cluster_steps=1, post_steps=0, hierarchical=hierarchical)
        m = ParticleWorldModel(cfg).double().eval()
        obj = torch.stack([torch.arange(10, dtype=torch.float64) * 0.01, torch.zeros(10, dtype=torch.float64),
                           torch.zeros(10, dtype=torch.float64)], 1)
        hand = torch.tensor([[-0.01, 0.0, 0.0]], dtype=torch.float64)
        z = torch.zeros(10, dtype=torch.long)
        b0 = ParticleBatch(obj, z, hand, torch.zeros(1, 3, dtype=torch.float64), torch.zeros(1, dtype=torch.long), 1)
        b1 = b0.replace(hand_disp=torch.tensor([[0.002, 0.0, 0.0]], dtype=torch.float64))
        with torch.no_grad():
            return (m.predict_displacement(b1) - m.predict_displacement(b0)).abs().sum(1)
    flat, hier = chain_response(False), chain_response(True)
    assert float(flat[0]) > 0 and float(flat[1:].max()) == 0.0
    assert float(hier[9]) > 0


def test_graph_network_is_differentiable_and_batched_flat():
    cfg = GraphNetConfig(node_in=4, edge_in=2, hidden=16, hierarchical=False)
    net = PropagationNetwork(cfg)
    g = Graph(node_feat=torch.randn(5, 4, requires_grad=True), edge_index=torch.tensor([[0, 1, 3], [1, 2, 4]]),
              edge_feat=torch.randn(3, 2), output_nodes=torch.tensor([2, 4]))
    out = net(g)
    assert out.shape == (2, 3)
    out.sum().backward()
    assert g.node_feat.grad is not None and float(g.node_feat.grad[0].abs().sum()) > 0  # 0 -> 1 -> 2 reaches output 2
    with pytest.raises(ValueError, match="hierarchy"):
        PropagationNetwork(GraphNetConfig(node_in=4, edge_in=2, hidden=8))(g)


def test_rollout_integrates_predictions():
    m = _model()
    b = _scene()
    disps = torch.randn(3, b.hand_pos.shape[0], 3, dtype=torch.float64) * 0.003
    traj = m.rollout(b, disps)
    assert traj.shape == (3, b.obj_pos.shape[0], 3)
    from crosshand.learn.model.clusters import clusters_torch as ct
    cl = ct(b.obj_pos, b.obj_batch, b.num_graphs, m.cfg.n_clusters)
    step1 = m.step(b.replace(hand_disp=disps[0], obj_cluster=cl))
    torch.testing.assert_close(traj[0], step1)
    step2 = m.step(b.replace(obj_pos=step1, hand_pos=b.hand_pos + disps[0], hand_disp=disps[1], obj_cluster=cl))
    torch.testing.assert_close(traj[1], step2)


def test_batched_rollout_of_candidate_sequences_equals_one_by_one():
    m = _model(history=1)
    b = _scene(B=1)
    S, H, Nh = 4, 3, b.hand_pos.shape[0]
    g = torch.Generator().manual_seed(3)
    disps = torch.randn(S, H, Nh, 3, generator=g, dtype=torch.float64) * 0.004
    hist = torch.randn(b.obj_pos.shape[0], 1, 3, generator=g, dtype=torch.float64) * 0.002
    pred = m.rollout_samples(b.obj_pos, b.hand_pos, disps, hist)
    assert pred.shape == (S, H, b.obj_pos.shape[0], 3)
    for s in range(S):
        one = m.rollout(b.replace(obj_hist=hist), disps[s])
        # float64, the same operations on a batch of S scenes vs one: sums of at most ~100 terms of
        # size ~1 per output, rounded in another order
        torch.testing.assert_close(pred[s], one, rtol=0, atol=100 * torch.finfo(torch.float64).eps * 0.1)
    assert not torch.allclose(pred[0], pred[1])  # the candidates differ


def test_hand_nodes_skip_the_node_update():
    m = _model()
    b = _scene()
    rows = []
    hook = m.net.pre.node.register_forward_hook(lambda mod, inp, out: rows.append(inp[0].shape[0]))
    with torch.no_grad():
        m(b)
    hook.remove()
    assert rows and set(rows) == {b.obj_pos.shape[0]}  # object nodes only, every step
