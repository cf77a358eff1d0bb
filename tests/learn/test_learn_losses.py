"""Particle-set distances: closed forms, references and masking."""
from __future__ import annotations

import itertools

import numpy as np
import torch

from crosshand.learn.losses import chamfer, emd_exact, mse, pad_by_batch, sinkhorn_emd


def test_mse_closed_form():
    x = torch.zeros(4, 3)
    y = torch.tensor([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 0], [1.0, 1.0, 1.0]])
    assert float(mse(x, y)) == (1 + 4 + 0 + 3) / 4


def test_chamfer_closed_form_and_masks():
    x = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0]]])
    y = torch.tensor([[[0.0, 0.5, 0]]])
    # x -> y: 0.5 and sqrt(1.25); y -> x: 0.5
    expect = (0.5 + np.sqrt(1.25)) / 2 + 0.5
    assert np.isclose(float(chamfer(x, y)[0]), expect)
    assert np.isclose(float(chamfer(x, y, squared=True)[0]), (0.25 + 1.25) / 2 + 0.25)
    # padding is ignored
    xp = torch.cat([x, torch.full((1, 3, 3), 9.0)], 1)
    mask = torch.tensor([[True, True, False, False, False]])
    assert np.isclose(float(chamfer(xp, y, x_mask=mask)[0]), expect)


def test_emd_exact_matches_brute_force_permutations():
    rng = np.random.default_rng(0)
    x, y = rng.random((6, 3)), rng.random((6, 3))
    best = min(np.mean(np.linalg.norm(x - y[list(p)], axis=1)) for p in itertools.permutations(range(6)))
    assert np.isclose(emd_exact(x, y), best)
    assert emd_exact(x, x[::-1]) < 1e-12


def test_sinkhorn_approaches_exact_emd_and_respects_masks():
    rng = np.random.default_rng(1)
    x, y = rng.random((30, 3)), rng.random((30, 3)) + 0.05
    exact = emd_exact(x, y)
    approx = float(sinkhorn_emd(torch.tensor(x)[None], torch.tensor(y)[None])[0])
    assert abs(approx - exact) / exact < 0.01
    # padded batch of two clouds of different sizes equals the per-cloud values
    pts = torch.tensor(np.concatenate([x, y[:20]]))
    batch = torch.repeat_interleave(torch.arange(2), torch.tensor([30, 20]))
    X, mx = pad_by_batch(pts, batch, 2)
    Y, my = pad_by_batch(torch.tensor(np.concatenate([y, x[:20]])), batch, 2)
    got = sinkhorn_emd(X, Y, mx, my)
    assert abs(float(got[1]) - emd_exact(y[:20], x[:20])) / emd_exact(y[:20], x[:20]) < 0.01
    # gradient points x towards y (moving all x by the mean offset reduces the cost)
    xt = torch.tensor(x)[None].requires_grad_()
    sinkhorn_emd(xt, torch.tensor(y)[None]).sum().backward()
    assert float((xt.grad[0].sum(0) * torch.tensor(y - x).mean(0)).sum()) < 0
