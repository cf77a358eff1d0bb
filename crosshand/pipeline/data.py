"""Step 1: the data. Simulated robot hands, and a measured domain that hides an effect.

Simulated: `crosshand generate` on the sim preset (configs/data/tiny.yaml: the coarse plasticine and
box-pushing envs) for `sim.hands` x `sim.tasks`. Measured: the same generator with the measured-
domain profile of configs/data/real_standin.yaml (the human hand, depth cameras with noise and
occlusion, no correspondences), on the plasticine env the robots used, with the preset's prior
replaced by `measured.hidden`: parameters drawn per episode, sealed in label files outside the
data root (sim/generate/sealed.py) and read only by the diagnosis step's scoring.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from crosshand.pipeline.steps import Context, StepResult

SIM = "sim"
MEASURED = "measured"
LABELS = "measured_labels"


def sim_generate_config(cfg: Any, folder: Path):
    from crosshand.core.config import decode_config, read_yaml
    from crosshand.core.paths import REPO_ROOT
    from crosshand.sim.generate import GenerateConfig

    d = read_yaml(_repo(cfg.sim.preset, REPO_ROOT))
    d.update(out=str(folder / SIM), hands=list(cfg.sim.hands), tasks=list(cfg.sim.tasks),
             episodes=int(cfg.sim.episodes), backend="local", progress=bool(cfg.progress))
    d["episode"] = dict(d.get("episode", {}), steps_per_primitive=int(cfg.sim.steps_per_primitive))
    envs = d.setdefault("envs", {})
    envs["plasticine"] = dict(envs.get("plasticine") or {}, preset=cfg.env)   # the demo's scene
    _absolute_presets(d, REPO_ROOT)
    return decode_config(GenerateConfig, d, f"{cfg.sim.preset} (demo sim data)")


def measured_generate_config(cfg: Any, folder: Path):
    from crosshand.core.config import config_to_dict, decode_config, read_yaml
    from crosshand.core.paths import REPO_ROOT
    from crosshand.sim.generate import GenerateConfig

    m = cfg.measured
    d = read_yaml(_repo(m.preset, REPO_ROOT))
    d.update(out=str(folder / MEASURED), hands=[m.hand], tasks=["plasticine"], episodes=int(m.episodes),
             seed=int(m.seed), backend="local", progress=bool(cfg.progress))
    d["episode"] = dict(d.get("episode", {}), n_primitives=int(m.primitives), steps_per_primitive=int(m.steps_per_primitive))
    d["envs"] = {"plasticine": {"preset": cfg.env}}   # the robots' env: the gap is the hidden effect alone
    dom = copy.deepcopy(d.get("domain", {}))
    dom["labels"] = str(folder / LABELS)
    dom["secret"] = str(m.secret)   # fixed by default: the same hidden draws and noise in every run
    dom["prior"] = {k: {f: v for f, v in config_to_dict(s).items() if v is not None} for k, s in m.hidden.items()}
    obs = dom.setdefault("observe", {})
    w, h = (int(x) for x in m.camera_pixels)
    for cam in obs.get("cameras", []):
        # the same field of view on fewer pixels
        old = cam.get("intrinsics", {})
        scale = w / float(old.get("width", w))
        cam["intrinsics"] = {"width": w, "height": h, "fx": float(old.get("fx", w)) * scale,
                             "fy": float(old.get("fy", old.get("fx", w))) * scale}
    obs.update(count=int(m.points), surface_radius=float(m.surface_radius))
    d["domain"] = dom
    _absolute_presets(d, REPO_ROOT)
    return decode_config(GenerateConfig, d, f"{m.preset} (demo measured data)")


def _repo(path: str, root: Path) -> Path:
    p = Path(path)
    return p if p.is_absolute() or p.exists() else root / p


def _absolute_presets(d: dict, root: Path) -> None:
    """Env presets named relative to the checkout work from any current directory."""
    for sec in d.get("envs", {}).values():
        if isinstance(sec, dict) and sec.get("preset"):
            sec["preset"] = str(_repo(sec["preset"], root))


def _episodes(root: Path) -> dict[str, int]:
    """'<hand>/<task>' -> complete episode files under a dataset root."""
    out: dict[str, int] = {}
    for f in sorted(root.glob("*/*/*.h5")):
        key = f"{f.parent.parent.name}/{f.parent.name}"
        out[key] = out.get(key, 0) + 1
    return out


def run(ctx: Context) -> StepResult:
    from crosshand.core.errors import CrosshandError
    from crosshand.sim.generate import run as generate

    folder = ctx.folder("1_data")
    res = StepResult()
    for name, cfg in ((SIM, sim_generate_config(ctx.cfg, folder)), (MEASURED, measured_generate_config(ctx.cfg, folder))):
        summary = generate(cfg)
        if summary.failures:
            first = summary.failures[0]
            raise CrosshandError(f"generate ({name}): {len(summary.failures)} episode(s) failed, first "
                                 f"{first.get('hand')}/{first.get('task')} #{first.get('index')}: {first.get('error')}")
        res.figures[f"{name} episodes"] = _episodes(folder / name)
        contact = summary.contact_all or summary.contact
        if contact:
            res.figures[f"{name} episodes touching the object"] = {k: f"{v[0]}/{v[1]}" for k, v in contact.items()}
        if summary.signal_noise:
            res.figures[f"{name} object motion / observation noise"] = {
                k: round(float(v.get("snr", 0.0)), 2) for k, v in summary.signal_noise.items()}
            res.figures[f"{name} motion per episode / per step / observation noise [mm]"] = {
                k: {"motion": round(1e3 * float(v.get("motion", 0.0)), 3),
                    "step": round(1e3 * float(v.get("step_motion", 0.0)), 3),
                    "noise": round(1e3 * float(v.get("noise", 0.0)), 3)} for k, v in summary.signal_noise.items()}
            for k, v in summary.signal_noise.items():
                print(f"[1_data] {k}: the object moves {v.get('motion', 0.0) * 1e3:.2f} mm per episode, the "
                      f"observation noise is {v.get('noise', 0.0) * 1e3:.2f} mm: SNR {v.get('snr', 0.0):.2f}"
                      + ("" if v.get("snr", 0.0) > 1 else " (below 1: the motion is within the noise)"), flush=True)
        res.outputs[f"{name} data"] = ctx.rel(folder / name)
        res.outputs[f"{name} summary"] = ctx.rel(folder / name / "generate_summary.json")
    m = ctx.cfg.measured
    hidden = ", ".join(f"{k} ~ {s.dist}[{s.low}, {s.high}]" if s.low is not None else f"{k} ~ {s.dist}"
                       for k, s in m.hidden.items())
    res.figures["measured frames per episode"] = 1 + m.primitives * m.steps_per_primitive
    res.notes.append(f"The measured domain is the {m.hand} hand seen by {m.camera_pixels[0]}x{m.camera_pixels[1]} "
                     f"depth cameras ({m.points} points per frame, no correspondences). Hidden in it, drawn "
                     f"per episode and sealed in label files outside the data: {hidden}. The robots' "
                     f"simulator and the diagnosis model do not have it.")
    return res
