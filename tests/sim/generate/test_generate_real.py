"""The measured-domain profile (domain.profile = real) on the stand-in env: prior draws, depth
cameras, and hidden parameters kept out of the data file."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from crosshand.core.config import decode_config
from crosshand.core.errors import ConfigError
from crosshand.sim.generate import GenerateConfig
from crosshand.sim.generate.prior import draw
from crosshand.sim.generate.runner import run
from crosshand.sim.generate.sealed import stored_secret
from crosshand.core.io import list_episodes, read_episode, read_labels, validate_episode
from crosshand.core.paths import REPO_ROOT

ROOT = REPO_ROOT
STANDIN = f"{Path(__file__).resolve().parent / 'test_generate_standin.py'}:make_standin_env"
PRIOR = {"plasticine.yield_stress": {"dist": "loguniform", "low": 6e3, "high": 1.5e4},
         "floor.friction": {"dist": "uniform", "low": 0.6, "high": 1.2},
         "gravity.direction": {"dist": "tilt", "max_deg": 2.0},
         "observe.noise.bias": {"dist": "normal", "mean": 0.0, "std": 5e-4},
         "observe.camera_offset.translation": {"dist": "uniform", "low": 1e-3, "high": 2e-3}}


def real_config(out: Path, labels: Path, **kw) -> GenerateConfig:
    data = {"out": str(out), "hands": ["toy"], "tasks": ["plasticine"], "episodes": 3, "batch": 2, "seed": 11,
            "episode": {"n_primitives": 1, "steps_per_primitive": 4}, "env_factory": STANDIN, "backend": "local",
            "progress": False,
            "domain": {"profile": "real", "labels": str(labels), "prior": PRIOR,
                       "observe": {"hand_occlusion": "particles", "count": 64, "surface_radius": 0.003,
                                   "cameras": [{"name": f"c{k}", "intrinsics": {"width": 160, "height": 120, "fx": 110, "fy": 110},
                                                "pose": {"eye": e, "target": [0.0, 0.0, 0.015]}}
                                               for k, e in enumerate([[0.3, 0.3, 0.3], [-0.3, 0.3, 0.3], [0.0, -0.4, 0.3]])]}}}
    data.update(kw)
    return decode_config(GenerateConfig, data)


def _all_attribute_text(path: Path) -> str:
    parts = []
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            parts.append(name)
            parts.extend(f"{k}={v}" for k, v in obj.attrs.items())
        parts.extend(f"{k}={v}" for k, v in f.attrs.items())
        f.visititems(visit)
    return "\n".join(parts)


def test_hidden_parameters_are_in_the_label_file_only(tmp_path):
    cfg = real_config(tmp_path / "data", tmp_path / "labels")
    summary = run(cfg)
    assert summary.written == 3 and not summary.failures
    files = list_episodes(tmp_path / "data")
    draws = []
    for p in files:
        validate_episode(p)
        ep = read_episode(p)
        assert ep.domain == "real" and not ep.has_correspondence and ep.embodiment == "toy"
        assert ep.object_particles.shape == (5, 64, 3)
        vis = ep.extra["object_visible"]
        assert vis.shape == (5, 64) and vis.dtype == bool and vis.any(axis=1).all()
        assert np.array_equal(vis.sum(1), np.minimum(ep.extra["object_measured_count"], 64))
        assert ep.extra_static["camera_intrinsics"].shape == (3, 3, 3)
        assert ep.extra_static["camera_extrinsics"].shape == (3, 4, 4)
        assert ep.meta.params["contact"] == "unknown" and not ep.contact.any()
        labels = read_labels(tmp_path / "labels", p)
        d = labels["prior_draws"]
        assert set(d) == set(PRIOR)
        assert 6e3 <= d["plasticine.yield_stress"] <= 1.5e4 and 0.6 <= d["floor.friction"] <= 1.2
        g = np.asarray(d["gravity.direction"])
        assert np.linalg.norm(g) == pytest.approx(1.0) and np.degrees(np.arccos(-g[2])) <= 2.0 + 1e-9
        # the drawn values were applied to that episode's scene
        assert labels["scene_params"]["plasticine.yield_stress"] == pytest.approx(d["plasticine.yield_stress"])
        assert np.allclose(labels["scene_params"]["gravity.direction"], g)
        offs = np.asarray(labels["camera_offsets"])
        assert offs.shape == (3, 6) and np.allclose(np.linalg.norm(offs[:, :3], axis=1), d["observe.camera_offset.translation"])
        assert labels["noise"]["bias"] == pytest.approx(d["observe.noise.bias"])
        assert "plasticine.yield_stress" in labels["config"]  # the full config (with the prior) is sealed here
        # nothing of it in the data file: no prior key, no drawn value, no scene parameter table
        text = _all_attribute_text(p)
        for key in PRIOR:
            assert key not in text
        for v in (d["plasticine.yield_stress"], d["floor.friction"], d["observe.noise.bias"]):
            assert repr(v) not in text and f"{v:.6g}" not in text
        assert "scene_params" not in text and "yield_stress" not in json.dumps(ep.meta.params)
        draws.append(d["plasticine.yield_stress"])
    assert len(set(draws)) == 3  # drawn per episode
    # same seed and the same secret: the same hidden draws and the same observed clouds
    again = real_config(tmp_path / "data2", tmp_path / "labels2")
    again.domain.secret = stored_secret(tmp_path / "labels")
    run(again)
    for p in files:
        q = tmp_path / "data2" / p.relative_to(tmp_path / "data")
        assert np.array_equal(read_episode(p).object_particles, read_episode(q).object_particles)
        la, lb = read_labels(tmp_path / "labels", p), read_labels(tmp_path / "labels2", q)
        assert {k: v for k, v in la.items() if k != "config"} == {k: v for k, v in lb.items() if k != "config"}


def test_labels_must_live_outside_the_data_root(tmp_path):
    with pytest.raises(ConfigError, match="inside the data root"):
        run(real_config(tmp_path / "data", tmp_path / "data" / "labels"))


def test_prior_draws_follow_their_distributions():
    from crosshand.sim.generate.config import PriorSpec

    prior = {"a.u": PriorSpec("uniform", low=1.0, high=3.0), "a.l": PriorSpec("loguniform", low=1e3, high=1e5),
             "a.n": PriorSpec("normal", mean=2.0, std=0.5, low=1.5), "a.t": PriorSpec("tilt", max_deg=10.0),
             "a.f": PriorSpec("fixed", vector=[1.0, 2.0])}
    d = [draw(prior, s) for s in range(4000)]
    u = np.array([x["a.u"] for x in d])
    assert 1.0 <= u.min() and u.max() <= 3.0 and u.mean() == pytest.approx(2.0, abs=0.05)
    lg = np.log10([x["a.l"] for x in d])
    assert lg.mean() == pytest.approx(4.0, abs=0.05)  # uniform in log: mean exponent in the middle
    n = np.array([x["a.n"] for x in d])
    assert n.min() == 1.5 and np.median(n) == pytest.approx(2.0, abs=0.05)
    t = np.array([x["a.t"] for x in d])
    ang = np.degrees(np.arccos(np.clip(-t[:, 2], -1, 1)))
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0) and ang.max() <= 10.0 + 1e-9
    # uniform over the cap: the share within 5 deg is (1 - cos 5) / (1 - cos 10) = 0.2505
    assert np.mean(ang <= 5.0) == pytest.approx(0.2505, abs=0.025)
    assert all(x["a.f"] == [1.0, 2.0] for x in d[:3])
    # a key's draws do not depend on which other keys exist
    assert draw({"a.u": prior["a.u"]}, 7)["a.u"] == d[7]["a.u"]


def test_hidden_config_keys_leave_the_data_file(tmp_path):
    import yaml

    cfg = real_config(tmp_path / "data", tmp_path / "labels", episodes=1,
                      envs={"plasticine": {"n_object": 20}})
    cfg.domain.hide = ["domain.prior", "envs"]
    run(cfg)
    p = list_episodes(tmp_path / "data")[0]
    text = read_episode(p).meta.config
    assert text.startswith("# hidden (in the label files): domain.prior, envs")
    shown = yaml.safe_load(text)
    assert "envs" not in shown and "prior" not in shown["domain"] and shown["seed"] == 11
    full = yaml.safe_load(read_labels(tmp_path / "labels", p)["config"])
    assert full["envs"] == {"plasticine": {"n_object": 20}} and set(full["domain"]["prior"]) == set(PRIOR)


def test_time_offset_shifts_and_clamps_the_observed_times():
    from crosshand.sim.generate.measured import interpolate_frames, interpolate_poses, shifted_frames

    T, dt = 6, 0.05
    x = np.arange(T, dtype=float)[:, None, None] * np.array([1.0, 0.0, 0.0])  # frame k at x = k
    for offset, want in ((0.0, np.arange(T)), (0.5 * dt, np.r_[0.0, np.arange(T - 1) + 0.5]),
                         (-dt, np.r_[np.arange(1, T), T - 1]), (10 * dt, np.zeros(T))):
        got = interpolate_frames(x, *shifted_frames(T, dt, offset))[:, 0, 0]
        np.testing.assert_allclose(got, want, atol=1e-12)
    # poses: position lerp, rotation slerp (a quarter turn about z between two frames -> an eighth)
    half = np.sqrt(0.5)
    poses = np.array([[0, 0, 0, 1, 0, 0, 0], [1, 0, 0, half, 0, 0, half]], float)
    mid = interpolate_poses(poses, *shifted_frames(2, dt, 0.5 * dt))[1]
    np.testing.assert_allclose(mid, [0.5, 0, 0, np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)], atol=1e-12)


def test_camera_latency_makes_a_moving_object_appear_where_it_was(tmp_path):
    """A cube moving +x at 1 cm per frame, seen with time_offset = one frame, appears ~1 cm behind
    where the same cameras see it without the offset (centroid of the measured points)."""
    from dataclasses import replace

    from crosshand.sim.generate.measured import MeasuredProfile

    cfg = real_config(tmp_path / "d", tmp_path / "l")
    cfg.domain.observe.count = 4000  # a dense resample: the centroid is then a sharp measure
    profile = MeasuredProfile(cfg, hand=None)
    g = np.linspace(-0.015, 0.015, 16)
    cube = np.stack(np.meshgrid(g, g, g + 0.015, indexing="ij"), -1).reshape(-1, 3)
    T, dt = 6, 0.05
    dense = cube[None] + np.arange(T)[:, None, None] * np.array([0.01, 0.0, 0.0])
    qpos, wrist = np.zeros((T, 1)), np.tile([0, 0, 1.0, 1, 0, 0, 0], (T, 1))
    far = np.full((T, 1, 3), 10.0)  # the hand is far away: no occlusion
    draws = profile.draw(3)
    quiet = replace(draws.noise, sigma_a=0.0, sigma_b=0.0, bias=0.0, outlier_fraction=0.0, dropout=0.0)

    def centroids(offset):
        d = replace(draws, noise=quiet, time_offset=offset)
        frames = profile.observe_episode(dense, qpos, wrist, far, d, np.random.default_rng(0), dt)
        return np.array([f.points[f.real].mean(axis=0) for f in frames])

    shift = centroids(dt) - centroids(0.0)
    assert shift[0] == pytest.approx(np.zeros(3), abs=1e-9)  # before the episode: held at frame 0
    np.testing.assert_allclose(shift[1:, 0], -0.01, atol=1.5e-3)
    assert np.abs(shift[1:, 1:]).max() < 1.5e-3


def test_no_label_is_recoverable_from_the_data_folder(tmp_path):
    """Sealed: everything under the data root (files, configs, summary) names no hidden value, and
    the published seeds with the full prior (the worst case: an attacker who knows it) reproduce no
    label; with the labels folder's secret they do (so the check can fail)."""
    from crosshand.sim.generate.config import PriorSpec
    from crosshand.sim.generate.sealed import CONFIG_FILE, SECRET_FILE, sealed_seed
    from crosshand.sim.generate.seeds import STREAM_PRIOR, episode_seed

    cfg = real_config(tmp_path / "data", tmp_path / "labels", episodes=2)
    run(cfg)
    secret = stored_secret(tmp_path / "labels")
    assert len(secret) == 64 and (tmp_path / "labels" / SECRET_FILE).is_file()
    full = (tmp_path / "labels" / CONFIG_FILE).read_text()
    assert "plasticine.yield_stress" in full and secret not in full  # the full config sits with the labels
    text = "\n".join(p.read_text() for p in (tmp_path / "data").rglob("*") if p.suffix in (".yaml", ".json"))
    text += "\n".join(_all_attribute_text(p) for p in list_episodes(tmp_path / "data"))
    assert secret not in text and "yield_stress" not in text and "prior" not in text.replace("domain.prior", "")
    prior = {k: PriorSpec(**v) for k, v in PRIOR.items()}
    for p in list_episodes(tmp_path / "data"):
        labels = read_labels(tmp_path / "labels", p)["prior_draws"]
        for v in (labels["plasticine.yield_stress"], labels["floor.friction"], labels["observe.noise.bias"]):
            assert repr(v) not in text and f"{v:.6g}" not in text
        published = read_episode(p).meta.seed
        _, _, index = p.stem.rpartition("-")
        for s in (published, episode_seed(cfg.seed, "toy", "plasticine", int(index)), cfg.seed):
            guess = draw(prior, s)
            assert guess["plasticine.yield_stress"] != labels["plasticine.yield_stress"]
        assert draw(prior, sealed_seed(secret, published, STREAM_PRIOR)) == labels


def test_a_resume_keeps_the_secret_and_a_foreign_secret_is_refused(tmp_path):
    cfg = real_config(tmp_path / "data", tmp_path / "labels", episodes=1)
    run(cfg)
    first = stored_secret(tmp_path / "labels")
    run(real_config(tmp_path / "data", tmp_path / "labels", episodes=2))  # resume: one more episode
    assert stored_secret(tmp_path / "labels") == first
    with pytest.raises(ConfigError, match="domain.secret differs"):
        run(_with_secret(real_config(tmp_path / "data", tmp_path / "labels", episodes=3), "ab" * 32))
    # a changed prior is a different dataset: refused before anything is written, no value shown
    other = real_config(tmp_path / "data", tmp_path / "labels", episodes=2)
    other.domain.prior["floor.friction"].high = 1.5
    before = sorted(p.name for p in (tmp_path / "labels").iterdir())
    with pytest.raises(ConfigError, match=r"domain\.prior\.floor\.friction\.high differ") as e:
        run(other)
    assert "1.5" not in str(e.value)
    assert sorted(p.name for p in (tmp_path / "labels").iterdir()) == before


def _with_secret(cfg, secret):
    cfg.domain.secret = secret
    return cfg


def test_signal_to_noise_closed_forms_and_the_summary(tmp_path):
    """chamfer of a cloud and its copy shifted by d along the normal of a plane grid (spacing >> d)
    is 2 d; the motion of a rigid translation by d is d. The generator reports the means per hand
    and task next to the labels, never in the data root."""
    from crosshand.sim.generate.signal_noise import SignalNoise, chamfer, summarise

    g = np.stack(np.meshgrid(np.arange(5) * 0.01, np.arange(5) * 0.01, [0.0], indexing="ij"), -1).reshape(-1, 3)
    d = 1e-4
    assert chamfer(g, g) == 0.0
    assert chamfer(g, g + [0.0, 0.0, d]) == pytest.approx(2 * d, rel=1e-9)
    dense = np.stack([g, g + [d, 0, 0], g + [2 * d, 0, 0]])
    real = np.ones(len(g), bool)
    sn = SignalNoise.of_episode(dense, g, real, g + [0, 0, d], real)
    assert sn.motion == pytest.approx(2 * d) and sn.step_motion == pytest.approx(d) and sn.noise == pytest.approx(2 * d)
    assert summarise([sn])["snr"] == pytest.approx(1.0)
    summary = run(real_config(tmp_path / "data", tmp_path / "labels", episodes=2))
    sn = summary.signal_noise["toy/plasticine"]
    assert sn["episodes"] == 2 and sn["noise"] > 0 and sn["motion"] >= 0
    assert "signal_noise" in (tmp_path / "labels" / "generate_summary.json").read_text()
    public = json.loads((tmp_path / "data" / "generate_summary.json").read_text())
    assert public["signal_noise"] == {} and public["contact"] == {}
