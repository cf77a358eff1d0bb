"""SceneConfig: a whole simulation run as one typed config (what `crosshand sim run` reads), and
`run_scene`, which simulates it and writes states, PLY files, PNG frames, a GIF and the resolved
config into an output folder (every file written atomically).

    grid, dt, stability, materials, effects      the static model (SolverConfig)
    bodies                                       particle volumes: box / sphere / cylinder / points
    batch, params                                B scenes; per-scene parameter values {name: [B]}
    moves                                        scripted collider velocities (frame granularity)
    substeps_per_frame, frames, output           what is written and how often
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import draccus
import numpy as np

from draccus.choice_types import ChoiceType

from crosshand.core.errors import ConfigError
from crosshand.core.registry import Registry, RegistryChoice
from crosshand.sim.mpm.config import SolverConfig
from crosshand.sim.mpm.particles import ParticleSet, assemble_state, from_points, sample_box, sample_cylinder, sample_sphere
from crosshand.sim.mpm.state import MPMState


@dataclass
class Body(RegistryChoice, ChoiceType, registry=Registry("body")):
    """A volume of particles of one material (YAML: `type: box`)."""

    material: str = "plasticine"                        # material instance name
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # initial velocity [m/s]
    spacing: Optional[float] = None                     # lattice spacing [m]; None: dx / 2
    jitter: float = 0.3                                 # random offset, fraction of the spacing

    def sample(self, dx: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _s(self, dx: float) -> float:
        return self.spacing if self.spacing else dx / 2


@Body.register("box")
@dataclass
class BoxBody(Body):
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)   # [m]
    size: tuple[float, float, float] = (0.05, 0.05, 0.05)  # full extents [m]

    def sample(self, dx, rng):
        return sample_box(self.center, self.size, self._s(dx), self.jitter, rng)


@Body.register("sphere")
@dataclass
class SphereBody(Body):
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.025

    def sample(self, dx, rng):
        return sample_sphere(self.center, self.radius, self._s(dx), self.jitter, rng)


@Body.register("cylinder")
@dataclass
class CylinderBody(Body):
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.025
    height: float = 0.05
    axis: str = "z"

    def sample(self, dx, rng):
        return sample_cylinder(self.center, self.radius, self.height, self._s(dx), self.axis, self.jitter, rng)


@Body.register("points")
@dataclass
class PointsBody(Body):
    path: str = ""        # .npy file of [n, 3] positions [m]; each point represents spacing^3

    def sample(self, dx, rng):
        p = Path(self.path)
        if not p.is_file():
            raise ConfigError(f"bodies: points file not found: {p}")
        return from_points(np.load(p), self._s(dx))


@dataclass
class MoveConfig:
    """Give a collider effect a constant velocity during [start, end) of simulated time (checked at
    every frame boundary), zero outside. The effect must offer `set_velocity(linear, shapes=...)`."""

    effect: str = "plate"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)   # [m/s]
    start: float = 0.0                                      # [s]
    end: float = math.inf                                   # [s]
    shapes: Optional[list[str]] = None                      # None: all shapes of the effect


@dataclass
class OutputConfig:
    states: bool = True           # states/frame_XXXX.npz (all scenes, exact MPMState)
    ply: bool = True              # ply/frame_XXXX_scene_YY.ply (active particles + attributes)
    render: bool = True           # frames/frame_XXXX.png of `render_scene` and animation.gif
    render_scene: int = 0
    color_by: str = "material"    # material | Jp | speed | height
    every: int = 1                # write every k-th frame (frame 0 and the last always)
    fps: float = 10.0
    width: int = 480
    height: int = 360
    azimuth_deg: float = 35.0
    elevation_deg: float = 25.0


@dataclass
class SceneConfig(SolverConfig):
    bodies: list[Body] = field(default_factory=lambda: [BoxBody(center=(0.16, 0.16, 0.12), size=(0.06, 0.06, 0.06))])
    batch: int = 1
    params: dict[str, list[float]] = field(default_factory=dict)   # "<instance>.<param>": [B] values
    n_particles: Optional[int] = None       # particle capacity per scene; None: the largest scene
    moves: list[MoveConfig] = field(default_factory=list)
    substeps_per_frame: int = 50
    frames: int = 20
    seed: int = 0
    output: OutputConfig = field(default_factory=OutputConfig)

    def validate(self) -> None:
        super().validate()
        if self.batch < 1 or self.frames < 1 or self.substeps_per_frame < 1:
            raise ConfigError(f"batch, frames and substeps_per_frame must be >= 1, got {self.batch}, "
                              f"{self.frames}, {self.substeps_per_frame}")
        for i, b in enumerate(self.bodies):
            if b.material not in self.materials:
                raise ConfigError(f"bodies[{i}].material {b.material!r} is not a scene material; materials: "
                                  f"{', '.join(self.materials)}")
        for name, values in self.params.items():
            if np.ndim(values) > 0 and len(values) != self.batch:
                raise ConfigError(f"params.{name}: {len(values)} values for batch = {self.batch} scenes")
        for i, m in enumerate(self.moves):
            if m.effect not in self.effects:
                raise ConfigError(f"moves[{i}].effect {m.effect!r} is not a scene effect; effects: "
                                  f"{', '.join(self.effects) or '(none)'}")
        if self.output.color_by not in ("material", "Jp", "speed", "height"):
            raise ConfigError(f"output.color_by must be material, Jp, speed or height, got {self.output.color_by!r}")
        if not 0 <= self.output.render_scene < self.batch:
            raise ConfigError(f"output.render_scene {self.output.render_scene} is not a scene (batch = {self.batch})")

    @property
    def frame_dt(self) -> float:
        return self.dt * self.substeps_per_frame


def _root_cause(e: BaseException) -> str:
    """draccus reports a failing __post_init__ as "couldn't instantiate"; dig out our message."""
    seen = e.__cause__ or e.__context__
    while seen is not None:
        if isinstance(seen, ConfigError):
            return f" ({seen})"
        seen = seen.__cause__ or seen.__context__
    return ""


def load_scene_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> SceneConfig:
    """YAML preset + dotted overrides -> SceneConfig (crosshand.core.config semantics: unknown keys are
    errors naming the key). Differs in one convenience: an override into a section the YAML does not
    mention (e.g. `effects.walls.mode=slip` with no `effects:` in the file) edits the default section
    instead of replacing it with a partial one."""
    import draccus.utils

    from crosshand.core.config import config_to_dict, decode_config, deep_merge, parse_overrides, read_yaml

    data = read_yaml(path) if path else {}
    tree = parse_overrides(overrides)
    defaults = config_to_dict(SceneConfig())
    for key, value in tree.items():
        if key not in data and isinstance(value, dict) and isinstance(defaults.get(key), dict):
            data[key] = defaults[key]
    data = deep_merge(data, tree)
    source = (str(path) if path else "defaults") + (" + overrides" if overrides else "")
    try:
        return decode_config(SceneConfig, data, source)
    except ConfigError:
        raise  # already names the source
    except draccus.utils.DraccusException as e:
        raise ConfigError(f"{source}: {e}{_root_cause(e)}") from None


def build_state(cfg: SceneConfig) -> MPMState:
    """The scene's bodies, sampled independently for each of the B scenes (seed + scene index)."""
    scenes = []
    for b in range(cfg.batch):
        rng = np.random.default_rng(cfg.seed + b)
        sets = []
        for body in cfg.bodies:
            x, vol = body.sample(cfg.grid.dx, rng)
            sets.append(ParticleSet(x, vol, body.material, tuple(body.velocity)))
        scenes.append(sets)
    return assemble_state(scenes, cfg.materials, n_particles=cfg.n_particles)


def apply_moves(solver: Any, moves: list[MoveConfig], t: float) -> None:
    by_effect: dict[str, list[MoveConfig]] = {}
    for m in moves:
        by_effect.setdefault(m.effect, []).append(m)
    for name, ms in by_effect.items():
        eff = solver.effects[name]
        if not hasattr(eff, "set_velocity"):
            raise ConfigError(f"moves: effect {name!r} ({eff.key}) has no set_velocity; only colliders can be moved")
        eff.set_velocity((0.0, 0.0, 0.0))
        for m in ms:
            if m.start <= t + 1e-12 < m.end:
                eff.set_velocity(tuple(m.velocity), shapes=m.shapes)


def _collider_points(solver: Any, b: int) -> np.ndarray:
    """Surface points of the box-shaped colliders of scene b (for the renders), [n, 3]."""
    from crosshand.core.frames import quat_to_matrix

    out = []
    for eff in solver.effects.values():
        shapes = getattr(eff, "shapes", None)
        if not shapes or not hasattr(eff, "pose"):
            continue
        pos, quat = eff.pose()
        for i, s in enumerate(shapes):
            if getattr(s, "kind", None) != "box" or s.half_extents is None:
                continue
            h = np.asarray(s.half_extents, float)
            u = np.linspace(-1.0, 1.0, 24)
            g = np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
            faces = [np.column_stack([g[:, 0] * h[0], g[:, 1] * h[1], np.full(len(g), sgn * h[2])]) for sgn in (-1, 1)]
            local = np.concatenate(faces)
            R = quat_to_matrix(np.asarray(quat[b, i], float))
            out.append(local @ R.T + pos[b, i])
    return np.concatenate(out) if out else np.zeros((0, 3))


def _colors(state: MPMState, b: int, mode: str, materials: list[str]):
    from crosshand.sim.render import id_colors, scalar_colors

    act = state.active[b]
    if mode == "material":
        return id_colors(state.material[b][act]), None
    values = {"Jp": state.Jp[b][act], "speed": np.linalg.norm(state.v[b][act], axis=1),
              "height": state.x[b][act][:, 2]}[mode]
    return scalar_colors(values, label=mode)


def run_scene(cfg: SceneConfig, out: str | Path | None, progress: bool = True,
              on_frame: Callable[[int, Any], None] | None = None) -> dict[str, Any]:
    """Simulate `cfg`; write into `out` (None: write nothing). Returns a summary dict."""
    from crosshand.core.config import save_config
    from crosshand.sim.mpm.solver import Solver

    cfg.validate()
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out_dir / "config.yaml")
    state = build_state(cfg)
    solver = Solver(cfg, cfg.batch, state.n_particles)
    for name, values in cfg.params.items():
        solver.set_param(name, np.asarray(values, float))
    solver.set_state(state)

    images: list[np.ndarray] = []
    view: dict[str, Any] = {}   # camera and floor hint, fitted on the first frame
    o = cfg.output

    def render(st: MPMState) -> np.ndarray:
        from crosshand.sim.render import CameraConfig, fit_camera, floor_grid, render_frame

        b = o.render_scene
        pts = st.active_x(b)
        shapes = _collider_points(solver, b)
        if not view:
            floor_z = float(cfg.grid.lo[2] + cfg.grid.padding * cfg.grid.dx)  # the default floor
            lo, hi = pts.min(0), pts.max(0)
            margin = 0.5 * float(np.max(hi - lo))
            frame_box = np.array([[lo[0] - margin, lo[1] - margin, floor_z], [hi[0] + margin, hi[1] + margin, hi[2]]])
            view["camera"] = fit_camera([pts, frame_box] + ([shapes] if len(shapes) else []),
                                        CameraConfig(width=o.width, height=o.height, azimuth_deg=o.azimuth_deg,
                                                     elevation_deg=o.elevation_deg))
            half = float(np.max(frame_box[1, :2] - frame_box[0, :2])) / 2
            center = 0.5 * (frame_box[0, :2] + frame_box[1, :2])
            view["floor"] = floor_grid(extent=half, spacing=half / 4, z=floor_z,
                                       center=(float(center[0]), float(center[1])), camera=view["camera"])
        rgb, bar = _colors(st, b, o.color_by, solver.material_names)
        # particle discs about one particle spacing wide on screen
        r_px = max(1.5, 0.6 * cfg.grid.dx / 2 * float(view["camera"].pixels_per_metre()))
        sets, colors, radii = [view["floor"], pts], ["0.8", rgb], [1.0, r_px]
        if len(shapes):
            sets.append(shapes)
            colors.append("0.45")
            radii.append(1.0)
        return render_frame(sets, colors, view["camera"], radii=radii, colorbar=bar, title=f"t = {st.time:.3f} s")

    def write(frame: int, st: MPMState) -> None:
        if out_dir is None:
            return
        if o.states:
            st.save(out_dir / "states" / f"frame_{frame:04d}.npz")
        if o.ply:
            from crosshand.sim.render import write_ply

            for b in range(st.batch):
                act = st.active[b]
                write_ply(out_dir / "ply" / f"frame_{frame:04d}_scene_{b:02d}.ply", st.x[b][act],
                          {"material": st.material[b][act], "Jp": st.Jp[b][act], "v": st.v[b][act]})
        if o.render:
            from crosshand.sim.render import save_png

            img = render(st)
            save_png(out_dir / "frames" / f"frame_{frame:04d}.png", img)
            images.append(img)

    t0 = time.perf_counter()
    write(0, solver.get_state())
    bar_ctx = None
    if progress:
        from crosshand.core.progress import progress_bar

        bar_ctx = progress_bar()
        bar_ctx.start()
        task = bar_ctx.add_task("simulating", total=cfg.frames)
    try:
        for frame in range(1, cfg.frames + 1):
            if cfg.moves:
                apply_moves(solver, cfg.moves, solver.time)
            solver.step(cfg.substeps_per_frame)
            if frame % o.every == 0 or frame == cfg.frames:
                st = solver.get_state()
                write(frame, st)
                if on_frame is not None:
                    on_frame(frame, st)
            if bar_ctx is not None:
                bar_ctx.update(task, advance=1)
    finally:
        if bar_ctx is not None:
            bar_ctx.stop()
    wall = time.perf_counter() - t0
    if out_dir is not None and o.render and images:
        from crosshand.sim.render import write_gif

        write_gif(images, out_dir / "animation.gif", fps=o.fps)
    n_active = int(state.counts().sum())
    summary = {"frames": cfg.frames, "substeps": cfg.frames * cfg.substeps_per_frame, "particles": n_active,
               "scenes": cfg.batch, "wall_s": wall,
               "particle_substeps_per_s": n_active * cfg.frames * cfg.substeps_per_frame / max(wall, 1e-9),
               "out": str(out_dir) if out_dir else None, "final_state": solver.get_state()}
    solver.close()
    return summary
