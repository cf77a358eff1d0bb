"""Dataset generation (crosshand.sim.generate, crosshand generate) against a stand-in env of the crosshand.sim.envs protocol."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from crosshand.core.config import decode_config, load_config
from crosshand.core.errors import ConfigError
from crosshand.sim.generate import GenerateConfig, episode_seed
from crosshand.sim.generate.runner import SUMMARY_FILE, plan, run
from crosshand.core.io import completed_episodes, list_episodes, parse_episode_path, read_episode, validate_episode
from crosshand.core.paths import REPO_ROOT

ROOT = REPO_ROOT
STANDIN = f"{Path(__file__).resolve().parent / 'test_generate_standin.py'}:make_standin_env"
ARRAYS = ("hand_particles", "hand_qpos", "wrist_pose", "object_particles", "action_qpos", "action_wrist", "contact",
          "hand_displacement")


def standin_config(out: Path, **kw) -> GenerateConfig:
    data = {"out": str(out), "hands": ["toy", "toy2"], "tasks": ["plasticine"], "episodes": 3, "batch": 2, "seed": 5,
            "episode": {"n_primitives": 2, "steps_per_primitive": 3}, "env_factory": STANDIN, "backend": "local",
            "progress": False}
    for k, v in kw.items():
        data[k] = v
    return decode_config(GenerateConfig, data)


def arrays(path: Path) -> dict[str, np.ndarray]:
    ep = read_episode(path)
    return {k: np.asarray(getattr(ep, k)) for k in ARRAYS}


def test_episode_seed_is_a_pure_function_of_config_seed_hand_task_index():
    s = episode_seed(0, "allegro", "push", 3)
    assert s == episode_seed(0, "allegro", "push", 3) and 0 <= s < 2 ** 31
    others = {episode_seed(1, "allegro", "push", 3), episode_seed(0, "leap", "push", 3),
              episode_seed(0, "allegro", "plasticine", 3), episode_seed(0, "allegro", "push", 4)}
    assert s not in others and len(others) == 4
    # the same in another process (Python's own hash() is salted per process)
    out = subprocess.run([sys.executable, "-c", "from crosshand.sim.generate import episode_seed; "
                          "print(episode_seed(0, 'allegro', 'push', 3))"], cwd=ROOT, capture_output=True, text=True)
    assert int(out.stdout) == s


def test_local_backend_end_to_end_files_describe_themselves(tmp_path):
    cfg = standin_config(tmp_path / "d")
    summary = run(cfg)
    assert summary.written == 6 and summary.failures == [] and summary.frames == 6 * 7
    files = list_episodes(tmp_path / "d")
    assert sorted(parse_episode_path(p) for p in files) == [(h, "plasticine", i) for h in ("toy", "toy2") for i in range(3)]
    for p in files:
        validate_episode(p)
        ep = read_episode(p)
        hand, task, i = parse_episode_path(p)
        assert ep.n_frames == 1 + 2 * 3 and ep.domain == "sim" and ep.has_correspondence
        assert ep.meta.seed == episode_seed(5, hand, task, i)
        again = decode_config(GenerateConfig, yaml.safe_load(ep.meta.config))  # the resolved config round-trips
        assert again.seed == 5 and again.episode.steps_per_primitive == 3 and again.env_factory == STANDIN
        assert ep.meta.params["scene"]["plasticine.yield_stress"] == 5e3
        assert [p["name"] for p in ep.meta.params["primitives"]] != [] and len(ep.meta.params["primitives"]) == 2
        assert ep.meta.code_version.startswith("crosshand")
    # the summary's contact tally is the files' own: episodes with any contact frame, per hand/task
    for hand in ("toy", "toy2"):
        touched = sum(bool(read_episode(p).contact.any()) for p in files if parse_episode_path(p)[0] == hand)
        assert summary.contact[f"{hand}/plasticine"] == [touched, 3]
        # recorded actions are what the env was driven with: the wrist target of the last step is reached
        assert np.allclose(ep.wrist_pose[1:], ep.action_wrist, atol=1e-6)
    written = json.loads((tmp_path / "d" / SUMMARY_FILE).read_text())
    assert written["written"] == 6
    # a second run finds everything complete and writes nothing
    again = run(cfg)
    assert again.written == 0 and again.already_complete == 6
    assert [p.stat().st_mtime_ns for p in files] == [p.stat().st_mtime_ns for p in list_episodes(tmp_path / "d")]


def test_same_seed_gives_identical_arrays_whatever_the_batching(tmp_path):
    run(standin_config(tmp_path / "a", batch=2))
    run(standin_config(tmp_path / "b", batch=3, episodes=2))  # other batch size, a prefix of the episodes
    run(standin_config(tmp_path / "c", batch=2, seed=6))
    for pb in list_episodes(tmp_path / "b"):
        pa = tmp_path / "a" / pb.relative_to(tmp_path / "b")
        a, b = arrays(pa), arrays(pb)
        assert all(np.array_equal(a[k], b[k]) for k in ARRAYS), pb.name
    pa = list_episodes(tmp_path / "a")[0]
    pc = tmp_path / "c" / pa.relative_to(tmp_path / "a")
    assert not np.array_equal(arrays(pa)["object_particles"], arrays(pc)["object_particles"])


def test_failing_episodes_are_reported_and_the_run_continues(tmp_path):
    bad_batch = episode_seed(5, "toy", "plasticine", 1)  # raises for its whole batch (a solver blow-up)
    bad_scene = episode_seed(5, "toy2", "plasticine", 2)  # turns NaN in its own scene only
    cfg = standin_config(tmp_path / "d", envs={"plasticine": {"fail_seeds": [bad_batch], "nan_seeds": [bad_scene]}})
    summary = run(cfg)
    fails = {(f["hand"], f["index"]): f for f in summary.failures}
    assert set(fails) == {("toy", 1), ("toy2", 2)}
    assert fails[("toy", 1)]["seed"] == bad_batch and "SimulationError" in fails[("toy", 1)]["error"]
    assert "non-finite velocity" in fails[("toy", 1)]["error"]
    assert fails[("toy2", 2)]["seed"] == bad_scene and "non-finite object_particles at frame 2" in fails[("toy2", 2)]["error"]
    assert summary.written == 4  # toy #0 shared the failing batch and was isolated and written
    names = {p.name for p in list_episodes(tmp_path / "d")}
    assert "toy-plasticine-000000.h5" in names and "toy-plasticine-000001.h5" not in names
    # the CLI reports them and exits with status 3; a re-run retries only the failed ones
    from crosshand.cli import main

    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(yaml.safe_dump({"out": str(tmp_path / "d"), "hands": ["toy", "toy2"], "tasks": ["plasticine"],
                                        "episodes": 3, "batch": 2, "seed": 5, "env_factory": STANDIN,
                                        "episode": {"n_primitives": 2, "steps_per_primitive": 3},
                                        "envs": {"plasticine": {"fail_seeds": [bad_batch], "nan_seeds": [bad_scene]}},
                                        "progress": False}))
    assert main(["generate", "--config", str(cfg_file), "--backend", "local"]) == 3
    summary = json.loads((tmp_path / "d" / SUMMARY_FILE).read_text())
    assert summary["written"] == 0 and summary["already_complete"] == 4 and len(summary["failures"]) == 2


def test_a_dataset_root_of_another_config_is_refused_naming_the_keys(tmp_path, capsys):
    """A re-run with other settings would mix two datasets under one description: refused before
    anything is written, naming the differing keys; execution keys and `episodes` may differ."""
    from crosshand.cli import main

    cfg = standin_config(tmp_path / "d", hands=["toy"], episodes=1)
    run(cfg)
    files = {p: p.stat().st_mtime_ns for p in (tmp_path / "d").rglob("*") if p.is_file()}
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(yaml.safe_dump({"out": str(tmp_path / "d"), "hands": ["toy"], "tasks": ["plasticine"],
                                        "episodes": 1, "batch": 2, "seed": 6, "env_factory": STANDIN,
                                        "episode": {"n_primitives": 2, "steps_per_primitive": 4}, "progress": False}))
    assert main(["generate", "--config", str(cfg_file), "--backend", "local"]) != 0
    err = capsys.readouterr().err
    assert "another config" in err and "episode.steps_per_primitive" in err and "seed: 5 -> 6" in err
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "d").rglob("*") if p.is_file()} == files  # nothing changed
    # more episodes of the same config, on another backend: allowed (episode i is the same)
    again = run(standin_config(tmp_path / "d", hands=["toy"], episodes=2, backend="local", workers=0))
    assert again.written == 1 and again.already_complete == 1
    # a root holding episodes without a recorded config: refused
    (tmp_path / "d" / "generate_config.yaml").unlink()
    with pytest.raises(ConfigError, match="no generate_config.yaml"):
        run(standin_config(tmp_path / "d", hands=["toy"], episodes=2))


def test_hand_uids_map_to_safe_distinct_folders():
    from crosshand.sim.generate.config import check_hand_uids, file_name

    assert file_name("procedural/7") == "procedural_7"
    check_hand_uids(["procedural/7", "allegro"])
    for bad in (["../x"], ["a/../b"], ["/abs"], [""], ["procedural/"]):
        with pytest.raises(ConfigError, match="path part"):
            check_hand_uids(bad)
    with pytest.raises(ConfigError, match="both map to the folder 'procedural_7'"):
        check_hand_uids(["procedural/7", "procedural_7"])
    with pytest.raises(ConfigError, match=r"'\.\.'"):
        decode_config(GenerateConfig, {"hands": ["../../etc"]}).validate()


def test_killed_run_resumes_to_a_complete_dataset(tmp_path):
    out = tmp_path / "d"
    cfg = {"out": str(out), "hands": ["toy"], "tasks": ["plasticine"], "episodes": 8, "batch": 1, "seed": 5,
           "env_factory": STANDIN, "episode": {"n_primitives": 1, "steps_per_primitive": 4},
           "envs": {"plasticine": {"sleep": 0.05}}, "backend": "local", "progress": False}
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(yaml.safe_dump(cfg))
    proc = subprocess.Popen([sys.executable, "-m", "crosshand.cli", "generate", "--config", str(cfg_file)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(list_episodes(out) if out.exists() else []) < 3:
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.02)
        time.sleep(0.11)  # land the kill somewhere inside an episode
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    n_before = len(list_episodes(out))
    assert 3 <= n_before < 8
    # a writer killed mid-write leaves a temp file: plant one of a dead pid as well
    (out / "toy" / "plasticine" / ".toy-plasticine-000007.h5.host.999999999.deadbeef.tmp").write_bytes(b"partial")
    from crosshand.core.atomic import temp_path_for

    gone = subprocess.Popen(["true"])
    gone.wait()  # a pid that just died
    mine = temp_path_for(out / "toy" / "plasticine" / "toy-plasticine-000007.h5")
    stale = mine.with_name(mine.name.replace(f".{os.getpid()}.", f".{gone.pid}."))
    stale.write_bytes(b"partial")
    summary = run(decode_config(GenerateConfig, cfg))  # the same config (another one is refused)
    assert summary.written == 8 - n_before and summary.already_complete == n_before and not summary.failures
    assert str(stale) in summary.removed_temp and not stale.exists()
    files = list_episodes(out)
    # the contact tally: this run's episodes, and beside it the whole dataset's (from the files)
    assert summary.contact["toy/plasticine"][1] == 8 - n_before
    touched = sum(bool(read_episode(p).contact.any()) for p in files)
    assert summary.contact_all == {"toy/plasticine": [touched, 8]}
    assert [parse_episode_path(p)[2] for p in files] == list(range(8))  # each episode exactly once
    for p in files:
        validate_episode(p)
    # identical to an uninterrupted run
    ref = tmp_path / "ref"
    run(decode_config(GenerateConfig, {**cfg, "out": str(ref)}))
    for p in files:
        a, b = arrays(p), arrays(ref / p.relative_to(out))
        assert all(np.array_equal(a[k], b[k]) for k in ARRAYS)
    done = completed_episodes(out)
    assert len(done.paths) == 8


def test_ray_backend_with_two_cpus(tmp_path):
    pytest.importorskip("ray")
    cfg = standin_config(tmp_path / "d", backend="ray", workers=2, hands=["toy"], episodes=4)
    summary = run(cfg)
    assert summary.written == 4 and not summary.failures and summary.workers == 2
    ref = standin_config(tmp_path / "ref", hands=["toy"], episodes=4)
    run(ref)
    for p in list_episodes(tmp_path / "d"):
        validate_episode(p)
        a, b = arrays(p), arrays(tmp_path / "ref" / p.relative_to(tmp_path / "d"))
        assert all(np.array_equal(a[k], b[k]) for k in ARRAYS)


def test_config_typos_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="episdes"):
        load_config(GenerateConfig, None, ["episdes=3"])
    with pytest.raises(ConfigError, match=r"domain.*prior.*dsit"):
        load_config(GenerateConfig, None, ["domain.profile=real", "domain.prior={floor.friction: {dsit: uniform}}"])
    with pytest.raises(ConfigError, match=r"domain.observe.*sigma_c"):
        load_config(GenerateConfig, None, ["domain.observe.noise.sigma_c=1"])
    with pytest.raises(ConfigError, match="backend 'rya'"):
        load_config(GenerateConfig, None, ["backend=rya"]).validate()
    with pytest.raises(ConfigError, match=r"envs.plasticine: unknown key\(s\) \['slep'\]"):
        run(standin_config(tmp_path / "d", envs={"plasticine": {"slep": 1}}))
    with pytest.raises(ConfigError, match=r"'Pinch'.*available: \['Press', 'Slide'\]"):
        run(standin_config(tmp_path / "d", episode={"primitives": ["Pinch"]}))
    with pytest.raises(ConfigError, match=r"domain.prior.*'floor.frictoin'.*known"):
        run(standin_config(tmp_path / "r", domain={"profile": "real", "observe": {"hand_occlusion": "particles"},
                                                   "prior": {"floor.frictoin": {"dist": "uniform", "low": 0, "high": 1}}}))
    with pytest.raises(ConfigError, match="observe.noise.sigma"):
        run(standin_config(tmp_path / "r", domain={"profile": "real", "observe": {"hand_occlusion": "particles"},
                                                   "prior": {"observe.noise.sigma": {"dist": "fixed", "value": 0}}}))


def test_presets_decode(tmp_path):
    for name in ("tiny", "paper", "real_standin"):
        cfg = load_config(GenerateConfig, ROOT / "configs" / "data" / f"{name}.yaml")
        cfg.validate()
    paper = load_config(GenerateConfig, ROOT / "configs" / "data" / "paper.yaml")
    assert paper.hands == ["ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm"]
    assert paper.tasks == ["plasticine", "push"] and paper.episodes == 100
    paper.out = str(tmp_path / "paper")
    units, done, _ = plan(paper)
    assert done == 0 and sum(len(u.indices) for u in units) == 1200 and max(len(u.indices) for u in units) == 4
    real = load_config(GenerateConfig, ROOT / "configs" / "data" / "real_standin.yaml")
    assert real.domain.profile == "real" and real.hands == ["human"] and len(real.domain.observe.cameras) == 4


def test_verify_existing_redoes_a_corrupt_file(tmp_path):
    cfg = standin_config(tmp_path / "d", hands=["toy"], episodes=2)
    run(cfg)
    victim = list_episodes(tmp_path / "d")[1]
    good = arrays(victim)
    victim.write_bytes(victim.read_bytes()[:200])  # truncated by something outside the generator
    assert run(cfg).written == 0  # a plain resume trusts finished files (atomic writes make them whole)
    cfg.verify_existing = True
    summary = run(cfg)
    assert summary.written == 1 and summary.already_complete == 1
    validate_episode(victim)
    assert all(np.array_equal(good[k], arrays(victim)[k]) for k in ARRAYS)
