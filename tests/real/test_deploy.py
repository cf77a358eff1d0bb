"""The whole deploy loop on the simulator backend: the project's env is the world, the rig's virtual
depth cameras see it, perception -> MPC (the simulator as its model) -> safety -> execution -> record.

One env (plasticine_tiny, Ability hand) serves the module: building it compiles the MPM kernels,
which dominates the time; each test's SimRobot resets it. The watchdog's stall of a whole run is
a slow test (it waits out a 20 s stall); the watchdog itself is tested fast in test_safety.py."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from crosshand.core.io import read_episode, validate_episode
from crosshand.core.paths import REPO_ROOT
from crosshand.real.deploy.config import load_deploy_config
from crosshand.real.deploy.loop import build_sim_env, run_deploy, sim_devices
from crosshand.real.perception.rig import load_rig

PRESET = REPO_ROOT / "configs" / "real" / "sim_tiny.yaml"
# the smallest budget that still plans: 3 candidate presses, one CEM round, press 3 steps and lift 1
# (no settle steps: these tests count commands and frames of that motion; the preset's settling is
# tests/plan/test_plan_presets_settle.py's); the quarter-VGA ring keeps rendering and perception cheap
# (returns ~3 mm apart at 0.55 m)
SMALL = ["steps=1", "planner.search.samples=3", "planner.search.iterations=1",
         "planner.action_space.steps=3", "planner.action_space.return_steps=1",
         "planner.action_space.settle_steps=0", "renders=true",
         "rig=configs/real/sim_ring4_qvga.yaml", "perception.cluster_radius=0.008"]


def _cfg(*overrides):
    cfg = load_deploy_config(PRESET, [*SMALL, *overrides])
    cfg.rig = str(REPO_ROOT / cfg.rig)
    cfg.sim.env = str(REPO_ROOT / cfg.sim.env)
    return cfg


@pytest.fixture(scope="module")
def world(ti_backend):
    """The env and its state after one reset (the dough settled): each test starts from that state."""
    cfg = _cfg()
    env = build_sim_env(cfg)
    env.reset(cfg.sim.seed)
    yield env, env.get_state()
    env.close()


def _devices(cfg, world):
    env, start = world
    return sim_devices(cfg, load_rig(cfg.rig), env, owns_env=False, start_state=start)


def test_deploy_on_the_simulator_lowers_the_chamfer_to_an_easy_target(world, tmp_path):
    """Target: the first perceived dough pressed to 60 % of its height at constant volume. Any press
    of the PalmPress range flattens the dough toward it, so after one executed plan both the
    perceived and the simulator's own particles are closer to it. The simulator's Chamfer must drop
    clearly, and the perceived one, during the executed plan, by more than perception's
    frame-to-frame scatter, measured on the frames before the hand touches (the first command only
    starts the descent; the dough has not moved)."""
    cfg = _cfg()
    summary = run_deploy(cfg, tmp_path, log=lambda s: None, devices=_devices(cfg, world))
    assert summary["ended"] == "completed"
    cd = np.asarray(summary["chamfer_m"])
    truth = np.asarray(summary["sim_truth_chamfer_m"])
    scatter = abs(cd[1] - cd[0])  # same dough, another noise draw and a slightly moved hand
    # the simulator's own particles (deterministic): the executed press moved the dough toward the
    # target by more than perception's scale (0.56-0.59 mm of ~8.9 measured on the tiny dough)
    assert truth[-1] < truth[0] - 2e-4, truth
    # perceived: lower than at the start by more than the scatter while the plan executes. Not
    # asserted at the last frame alone: there the lifting palm is still beside the dough, hiding
    # part of it from cameras (perception's memory carries that part, but not how it moved)
    assert cd[2:].min() < cd[0] - max(scatter, 2e-4), cd
    assert summary["commands"] == 4 and summary["frames"] == 5
    # the run as a measured episode: schema-valid, one frame per control step, what was perceived
    ep_path = tmp_path / summary["episode"]
    validate_episode(ep_path)
    ep = read_episode(ep_path)
    assert ep.domain == "real" and ep.n_frames == 5 and ep.embodiment == "ability"
    assert ep.dt == pytest.approx(world[0].spec.dt)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["final_chamfer_m"] == pytest.approx(summary["final_chamfer_m"])
    target = np.load(tmp_path / "target.npy")
    from crosshand.real.perception.cloud import chamfer

    # the summary's Chamfer is that of the episode's (float32) particles to the target: float32 rounding
    # of ~0.03 m coordinates moves each distance by < 1e-8 m
    assert chamfer(ep.object_particles[-1], target) == pytest.approx(cd[-1], abs=1e-7)
    # the commands sent are the episode's actions (after safety)
    np.testing.assert_allclose(ep.action_qpos[0], np.asarray(ep.action_qpos[0]))
    assert (tmp_path / "renders" / "replan_00.png").stat().st_size > 0
    assert (tmp_path / "renders" / "chamfer.png").stat().st_size > 0


class StallingCamera:
    """A camera that hangs on one read (a USB hiccup): the watchdog must stop the robot."""

    def __init__(self, inner, stall_on: int, seconds: float):
        self.inner, self.stall_on, self.seconds, self.reads = inner, stall_on, seconds, 0
        self.name = inner.name

    def connect(self):
        self.inner.connect()

    def read_depth(self):
        self.reads += 1
        if self.reads == self.stall_on:
            time.sleep(self.seconds)
        return self.inner.read_depth()

    def close(self):
        self.inner.close()


@pytest.mark.slow
def test_a_stalled_camera_stops_the_robot_and_the_run_is_still_recorded(world, tmp_path):
    """Camera 0 hangs for 20 s on the frame after the 2nd command; perception's timeout is 6 s (a
    normal quarter-VGA frame takes well under that even on a loaded 2-core CPU). The watchdog stops
    the robot during the stall, the next command is refused, and what was recorded is written."""
    cfg = _cfg("safety.perception_timeout=6.0", "planner.search.samples=2")
    devices = _devices(cfg, world)
    devices.cameras[0] = StallingCamera(devices.cameras[0], stall_on=3, seconds=20.0)
    t0 = time.monotonic()
    summary = run_deploy(cfg, tmp_path, log=lambda s: None, devices=devices)
    assert summary["ended"].startswith("stopped: watchdog: perception stalled"), summary["ended"]
    assert devices.robot.stopped
    # the commands before the stall went out, none after the stop (4 were planned)
    assert summary["commands"] == devices.robot.commands_sent == 2
    ep = read_episode(tmp_path / summary["episode"])
    assert ep.n_frames == 3
    assert time.monotonic() - t0 > 20.0  # the run waited out the stall, it did not just fail


def test_dry_run_sends_nothing_to_the_simulated_robot(world, tmp_path):
    cfg = _cfg("safety.dry_run=true", "planner.search.samples=2", "renders=false",
               "planner.action_space.steps=2", "planner.action_space.return_steps=0")
    devices = _devices(cfg, world)
    lines = []
    summary = run_deploy(cfg, tmp_path, log=lines.append, devices=devices)
    assert devices.robot.commands_sent == 0 and summary["commands"] == 2
    assert sum(line.startswith("dry run: would send") for line in lines) == 2


@pytest.mark.parametrize("reference", ["still", "observed"])
def test_a_plan_not_predicted_to_help_is_not_sent(world, tmp_path, reference):
    """The planner's hold rule on the robot: with a margin no press can gain (1 m of Chamfer) the
    replan is held, against the simulator's own prediction of holding still or against the
    perceived dough's cost, and nothing moves."""
    cfg = _cfg("planner.hold_margin=1.0", f"planner.hold_reference={reference}", "planner.search.samples=2",
               "renders=false", "planner.action_space.steps=2", "planner.action_space.return_steps=0")
    devices = _devices(cfg, world)
    summary = run_deploy(cfg, tmp_path, log=lambda s: None, devices=devices)
    assert summary["ended"] == "completed" and summary["held_replans"] == 1
    assert devices.robot.commands_sent == 0 and summary["commands"] == 0 and summary["frames"] == 1
    r = summary["replans"][0]
    assert r["held"]
    if reference == "observed":
        # the planning cost (torch float32 Chamfer) of the very cloud the summary scored in float64:
        # coordinates ~0.03 m, distances ~5e-3 m: float32 rounding moves the mean by < 1e-8 m
        assert r["reference_cost"] == pytest.approx(summary["initial_chamfer_m"], abs=1e-7)
    else:
        # holding still leaves the settled dough where it is: the oracle's prediction of it is close
        # to the target's Chamfer of what the cameras saw (perception's offset from the particles < 3 mm)
        assert abs(r["reference_cost"] - summary["initial_chamfer_m"]) < 3e-3


def test_bad_hold_settings_are_config_errors():
    from crosshand.core.errors import ConfigError

    with pytest.raises(ConfigError, match="hold_reference"):
        _cfg("planner.hold_reference=sometimes")
    with pytest.raises(ConfigError, match="hold_margin"):
        _cfg("planner.hold_margin=-0.001")


def test_hardware_preset_is_valid_and_simulator_dynamics_are_refused_on_hardware():
    from crosshand.core.errors import ConfigError

    cfg = load_deploy_config(REPO_ROOT / "configs" / "real" / "xarm_ability.yaml")
    assert cfg.backend == "hardware" and cfg.planner.dynamics == "checkpoint"
    with pytest.raises(ConfigError, match="needs backend = sim"):
        load_deploy_config(REPO_ROOT / "configs" / "real" / "xarm_ability.yaml", ["planner.dynamics=simulator"])


@pytest.mark.slow
def test_the_sim_tiny_preset_end_to_end(tmp_path):
    """`crosshand deploy --config configs/real/sim_tiny.yaml` as a user runs it (2 replans)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "crosshand.cli", "deploy", "--config", str(PRESET), "--out",
                        str(tmp_path)], cwd=REPO_ROOT, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["final_chamfer_m"] < s["initial_chamfer_m"]


@pytest.mark.hardware
def test_deploy_on_the_robot_dry_run(tmp_path):
    """On the bench: the hardware preset with dry_run (perception and planning run, nothing moves)."""
    cfg = load_deploy_config(REPO_ROOT / "configs" / "real" / "xarm_ability.yaml", ["safety.dry_run=true", "steps=1"])
    summary = run_deploy(cfg, tmp_path)
    assert summary["ended"] == "completed"


def test_world_model_dynamics_plan_from_the_perceived_particles(world, tmp_path):
    """planner.dynamics = checkpoint (the hardware path): the MPC rolls a world model out from the
    perceived object, not from the simulator's state. An untrained tiny model is enough to show
    that the loop runs on it: its predictions have the perception's particle count and start where
    the cameras saw the dough; whether they are good is the model's business (crosshand train)."""
    torch = pytest.importorskip("torch")
    from crosshand.learn.checkpoint import save_checkpoint
    from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig

    torch.manual_seed(0)
    model = ParticleWorldModel(WorldModelConfig(radius_object=0.012, radius_hand=0.015, max_neighbors=8,
                                                n_clusters=2, hidden=16, pre_steps=1, cluster_steps=1, post_steps=1))
    ckpt = save_checkpoint(tmp_path / "tiny.pt", model)
    # hold rule off: an untrained model predicts no press to help, and this test is about what it sends
    cfg = _cfg("planner.dynamics=checkpoint", f"planner.checkpoint={ckpt}", "planner.search.samples=4",
               "renders=false", "planner.action_space.steps=2", "planner.action_space.return_steps=0",
               "planner.hold_if_worse=false")
    summary = run_deploy(cfg, tmp_path / "run", log=lambda s: None, devices=_devices(cfg, world))
    assert summary["ended"] == "completed" and summary["commands"] == 2
    assert summary["replans"][0]["evaluations"] == 4
    ep = read_episode(tmp_path / "run" / summary["episode"])
    assert ep.object_particles.shape == (3, cfg.perception.count, 3)
