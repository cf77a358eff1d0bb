"""How the generator builds and talks to environments (the crosshand.sim.envs protocol, sim/envs/base.py).

An env factory is `module:function(task, hand, batch, section, arch) -> Env` (or
`path/to/file.py:function`); `section` is the
task's `envs.<task>` mapping of the generate config (an optional `preset:` YAML file, then keys that
override it). The default factory builds the project's own envs (crosshand.sim.envs.make_env). A factory
module may define `check_section(task, hand, batch, section)` to validate a section up front (the
driver calls it before any work starts, so a typo fails at once, naming the key).

Optional env capabilities the generator uses when present (and works around when not):
  env.solver.params() / set_param(name, [B])   per-scene material and effect parameters
  env.env_params() / set_env_param(name, [B])  the env's own per-scene parameters ('env.table_friction',
                                               'env.box.mass', 'env.box.friction')
  env.dough_particles(b) -> [n, 3]             every MPM particle of a scene (what cameras see)
  env.settle()                                 let the object come to rest again after parameters were
                                               set (the measured profile calls it after its prior's draws)
"""
from __future__ import annotations

import importlib
import importlib.util
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from crosshand.core.config import decode_config, deep_merge, read_yaml
from crosshand.core.errors import ConfigError

THREADS_ENV = "CROSSHAND_GENERATE_THREADS"  # set by the Ray backend: CPU threads per worker process


def _resolve_preset(path: str) -> Path:
    from crosshand.core.paths import REPO_ROOT

    p = Path(path).expanduser()
    if p.is_file() or p.is_absolute():
        return p
    in_repo = REPO_ROOT / p
    return in_repo if in_repo.is_file() else p


def env_config_data(task: str, hand: str, batch: int, section: dict[str, Any]) -> dict[str, Any]:
    data = dict(section)
    preset = data.pop("preset", None)
    base = read_yaml(_resolve_preset(preset)) if preset else {}
    data = deep_merge(base, data)
    data.setdefault("type", task)
    if data["type"] != task:
        raise ConfigError(f"envs.{task}: type {data['type']!r} does not match the task {task!r}")
    for key in ("hand", "batch"):
        if key in section:
            raise ConfigError(f"envs.{task}.{key}: set by the generator (hands, batch), not in the env section")
    data["hand"], data["batch"] = hand, batch
    if isinstance(data.get("material"), dict) and "type" not in data["material"]:
        data["material"] = {"type": "von_mises", **data["material"]}
    return data


def check_section(task: str, hand: str, batch: int, section: dict[str, Any]) -> Any:
    """Decode (and validate) the env config of a task without building the env."""
    from crosshand.sim.envs.config import EnvConfig

    return decode_config(EnvConfig, env_config_data(task, hand, batch, section), source=f"envs.{task}")


def crosshand_env(task: str, hand: str, batch: int, section: dict[str, Any], arch: str = "cpu") -> Any:
    """The default factory: the project's plasticine / push env for one hand."""
    from crosshand.sim import backend
    from crosshand.sim.envs import make_env

    threads = int(os.environ.get(THREADS_ENV, "0") or 0)
    backend.init(arch, **({"cpu_max_num_threads": threads} if threads > 0 and arch == "cpu" else {}))
    return make_env(check_section(task, hand, batch, section))


def _import(module_name: str) -> Any:
    """A module by dotted name, or a Python file by path (`path/to/file.py`, loaded once per process)."""
    import sys

    if not module_name.endswith(".py"):
        return importlib.import_module(module_name)

    path = Path(module_name).expanduser().resolve()
    key = f"crosshand_env_factory_{abs(hash(str(path)))}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, path)
    if spec is None or spec.loader is None or not path.is_file():
        raise ImportError(f"no Python file {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    return module


def load_factory(spec: str) -> tuple[Callable[..., Any], Callable[..., Any] | None]:
    """'module:function' or 'file.py:function' -> (factory, the module's check_section or None)."""
    module_name, _, func = spec.rpartition(":")
    try:
        module = _import(module_name)
    except ImportError as e:
        raise ConfigError(f"env_factory {spec!r}: cannot import {module_name!r}: {e}") from None
    factory = getattr(module, func, None)
    if not callable(factory):
        raise ConfigError(f"env_factory {spec!r}: {module_name} has no function {func!r}")
    check = getattr(module, "check_section", None)
    return factory, check if callable(check) else None


# ---- optional capabilities ---------------------------------------------------------------------
def scene_params(env: Any) -> dict[str, np.ndarray]:
    """'<instance>.<param>' (the solver's) and 'env.<name>' (the env's own, env.env_params()) ->
    per-scene values [B] / [B, k] (empty if the env has none)."""
    out: dict[str, np.ndarray] = {}
    solver = getattr(env, "solver", None)
    if solver is not None and hasattr(solver, "params"):
        out.update({k: np.asarray(v) for k, v in solver.params().items()})
    own = getattr(env, "env_params", None)
    if callable(own):
        out.update({k: np.asarray(v) for k, v in own().items()})
    return out


def set_scene_params(env: Any, values: dict[str, np.ndarray]) -> None:
    """Set per-scene parameters (solver ones, and 'env.*' through env.set_env_param); ConfigError
    naming the unknown ones (with the known names)."""
    if not values:
        return
    known = scene_params(env)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f"domain.prior: {unknown} are not parameters of the {env.spec.task} env; known: "
                          f"{', '.join(sorted(known)) or '(this env has no per-scene parameters)'}")
    for name, v in values.items():
        if name.startswith("env."):
            env.set_env_param(name, v)
        else:
            env.solver.set_param(name, v)


def dense_object_points(env: Any, obs: Any, b: int) -> np.ndarray:
    """All points of scene b's object the cameras can see: every MPM particle of the dough where the
    env exposes them, else the observed object particles (a box's surface points)."""
    fn = getattr(env, "dough_particles", None)
    if callable(fn):
        return np.asarray(fn(b), dtype=np.float64)
    return np.asarray(obs.object_particles[b], dtype=np.float64)
