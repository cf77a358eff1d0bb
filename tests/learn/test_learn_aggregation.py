"""Degree-normalised aggregation (model.aggregation=mean): the aggregate does not grow with the
point density; the default (sum) and earlier checkpoints are unchanged."""
from __future__ import annotations

import torch
import pytest

from crosshand.learn.checkpoint import load_world_model, model_from_payload, read_checkpoint, save_checkpoint
from crosshand.learn.model import Graph, GraphNetConfig, ParticleBatch, ParticleWorldModel, PropagationNetwork, WorldModelConfig
from crosshand.learn.model.graph_net import Hierarchy
from crosshand.learn.model.particle_model import feature_spec, inverse_in_degree

# float64 throughout: a sum of k equal messages weighted 1/k each, against one message, differs by a
# few ulp of the aggregate (~1e-16 relative) per step; 1e-12 leaves room for the 7 propagation steps
# and the MLPs between them, and is far below the O(1) relative change a summed doubling makes
TOL = 1e-12


def _graph(seed=0, n=7, hierarchical=True):
    """A random graph: node 0..n-1, every receiver but the last with 1-3 relations; two clusters."""
    g = torch.Generator().manual_seed(seed)
    send, recv = [], []
    for r in range(n - 1):
        others = [s for s in torch.randperm(n, generator=g).tolist() if s != r]
        for s in others[:1 + r % 3]:
            send.append(s)
            recv.append(r)
    ei = torch.tensor([send, recv])
    hier = None
    if hierarchical:
        member_cluster = torch.tensor([i % 2 for i in range(n)])
        hier = Hierarchy(member_node=torch.arange(n), member_cluster=member_cluster,
                         member_feat=torch.randn(n, 4, generator=g, dtype=torch.float64),
                         edge_index=torch.tensor([[0, 1], [1, 0]]), edge_feat=torch.randn(2, 4, generator=g, dtype=torch.float64),
                         num_clusters=2)
    return Graph(node_feat=torch.randn(n, 5, generator=g, dtype=torch.float64), edge_index=ei,
                 edge_feat=torch.randn(ei.shape[1], 3, generator=g, dtype=torch.float64),
                 output_nodes=torch.arange(n), hierarchy=hier)


def _doubled(g: Graph) -> Graph:
    """Every node duplicated (node i + n is a copy of i): each relation s -> r becomes the four
    s -> r, s' -> r, s -> r', s' -> r', so every receiver gets each message twice (density doubled);
    the copies join their original's cluster."""
    n = g.node_feat.shape[0]
    s, r = g.edge_index
    ei = torch.cat([torch.stack([s + a, r + b]) for a in (0, n) for b in (0, n)], 1)
    ef = g.edge_feat.repeat(4, 1)
    h = g.hierarchy
    hier = Hierarchy(member_node=torch.arange(2 * n), member_cluster=h.member_cluster.repeat(2),
                     member_feat=h.member_feat.repeat(2, 1), edge_index=h.edge_index, edge_feat=h.edge_feat,
                     num_clusters=h.num_clusters)
    return Graph(node_feat=g.node_feat.repeat(2, 1), edge_index=ei, edge_feat=ef,
                 output_nodes=torch.arange(2 * n), hierarchy=hier)


def _mean_weights(g: Graph) -> Graph:
    n = g.node_feat.shape[0]
    g.edge_weight = inverse_in_degree(g.edge_index[1], n, torch.float64)
    return g


def _net():
    torch.manual_seed(0)
    return PropagationNetwork(GraphNetConfig(node_in=5, edge_in=3, hier_in=4, hidden=16)).double().eval()


def test_mean_aggregate_is_unchanged_by_doubling_the_density_and_sum_is_not():
    net = _net()
    g = _graph()
    n = g.node_feat.shape[0]
    with torch.no_grad():
        one = net(_mean_weights(_graph()))
        two = net(_mean_weights(_doubled(_graph())))
        one_sum, two_sum = net(g), net(_doubled(_graph()))
    assert torch.allclose(two[:n], one, rtol=TOL, atol=TOL) and torch.allclose(two[n:], one, rtol=TOL, atol=TOL)
    # the plain sum sees twice the messages: a wrong (unnormalised) mean would fail the line above
    assert (two_sum[:n] - one_sum).abs().max() > 1e-3 * one_sum.abs().max()


def test_unit_edge_weights_are_the_plain_sum():
    net = _net()
    g = _graph()
    with torch.no_grad():
        plain = net(g)
        g.edge_weight = torch.ones(g.edge_index.shape[1], dtype=torch.float64)
        assert torch.equal(net(g), plain)  # 1.0 * m is m exactly


def _scene(seed=0):
    g = torch.Generator().manual_seed(seed)
    obj = torch.rand(60, 3, generator=g, dtype=torch.float64) * 0.06
    hand = torch.rand(20, 3, generator=g, dtype=torch.float64) * 0.06
    disp = torch.randn(20, 3, generator=g, dtype=torch.float64) * 0.004
    return ParticleBatch(obj, torch.zeros(60, dtype=torch.long), hand, disp, torch.zeros(20, dtype=torch.long), 1)


def _model(**kw):
    torch.manual_seed(0)
    m = ParticleWorldModel(WorldModelConfig(radius_object=0.03, radius_hand=0.03, max_neighbors=8, n_clusters=4,
                                            hidden=32, **kw)).double()
    m.set_stats({"hand_disp_rms": 0.004, "object_disp_rms": 0.002})
    return m.eval()


def test_mean_weights_average_each_relation_type_separately():
    m = _model(aggregation="mean")
    b = _scene()
    g = m.build_graph(b)
    No = b.obj_pos.shape[0]
    is_hand = g.edge_feat[:, 8] == 1  # the is_hand_object edge feature
    assert is_hand.any() and (~is_hand).any()
    recv = g.edge_index[1]
    for kind in (is_hand, ~is_hand):
        total = torch.zeros(No, dtype=torch.float64).index_add_(0, recv[kind], g.edge_weight[kind])
        has = torch.zeros(No, dtype=torch.bool)
        has[recv[kind]] = True
        # each receiver's weights of one type sum to 1 (a mean over all relations together, which
        # lets the object degree dilute the hand's effect, would not)
        assert torch.allclose(total[has], torch.ones(int(has.sum()), dtype=torch.float64), rtol=0, atol=1e-15)
        assert torch.all(total[~has] == 0)
    assert _model().build_graph(b).edge_weight is None  # sum: no weights, the graph of earlier code


def test_unknown_aggregation_is_refused():
    with pytest.raises(ValueError, match="model.aggregation"):
        WorldModelConfig(aggregation="max").validate()


def test_earlier_checkpoint_without_the_field_loads_and_predicts_the_same(tmp_path):
    m = _model()
    b = _scene()
    assert "aggregation" not in feature_spec(m.cfg)["relations"]  # the spec of earlier code, unchanged
    path = save_checkpoint(tmp_path / "old.pt", m)
    payload = read_checkpoint(path)
    del payload["model_config"]["aggregation"]  # as written before the option existed
    old = model_from_payload(payload).double().eval()
    assert old.cfg.aggregation == "sum"
    with torch.no_grad():  # the same file's weights, read with and without the field
        assert torch.equal(old(b), load_world_model(path).double()(b))


def test_mean_checkpoint_round_trip(tmp_path):
    m = _model(aggregation="mean")
    b = _scene()
    path = save_checkpoint(tmp_path / "mean.pt", m)
    back = load_world_model(path).double()
    assert back.cfg.aggregation == "mean"
    as_sum = read_checkpoint(path)
    as_sum["model_config"]["aggregation"] = "sum"  # the same weights aggregated by sum
    with pytest.raises(Exception, match="feature spec"):  # the spec records the aggregation
        model_from_payload(as_sum)
    with torch.no_grad():
        # the round trip keeps the weights (the file may store them in float32: compare at that rounding)
        assert torch.allclose(back(b), m(b), rtol=1e-5, atol=1e-6)
