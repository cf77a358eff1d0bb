"""Cold compile vs run time of the coupled plasticine env, with and without Taichi's advanced
optimisation (crosshand.sim.backend.fast_compile, $CROSSHAND_TI_FAST_COMPILE).

    .venv/bin/python bench/compile.py [--preset configs/envs/plasticine_tiny.yaml] [--substeps 1500]
    .venv/bin/python bench/compile.py --demo runs/compile_demo [--steps 1_data,4_diagnose] [demo overrides ...]

Each mode runs in a fresh interpreter with an empty Taichi offline cache (a cold machine, as CI
and a first `make demo` see it): build + first reset (compiles every kernel, settles the dough),
then `--substeps` more solver substeps (run time alone). Prints both modes and the ratios
fast / optimised, measured in the same run.

`--demo OUT`: where a cold `make demo` spends its Taichi compile time. The demo's steps run in one
fresh interpreter with an empty Taichi offline cache and an empty $CROSSHAND_CACHE (unless
--warm), every kernel build timed (Python AST transform and the first launch, which compiles or
loads the kernel), grouped per step by kernel function: the count of built instances says how
many distinct models (or fields, for Taichi's own copy kernels) were compiled. `--steps` runs only
those steps (a step whose inputs are missing must come with the step that makes them, or reuse
OUT from an earlier call).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, sys, time
from crosshand.sim import backend
backend.init(sys.argv[1])
from crosshand.sim.envs import load_env_config, make_env
t0 = time.perf_counter()
env = make_env(load_env_config(sys.argv[2]))
env.reset(0)
t1 = time.perf_counter()
env.solver.step(1)
t2 = time.perf_counter()
env.solver.step(int(sys.argv[3]))
t3 = time.perf_counter()
print(json.dumps({"cold_build_reset_s": t1 - t0, "step_s": t3 - t2, "device": backend.device_name()}))
"""


DEMO_CHILD = r"""
import dataclasses, json, sys, time
from taichi.lang import kernel_impl

K = kernel_impl.Kernel
_materialize, _launch = K.materialize, K.launch_kernel
state = {"step": "setup"}
rows = []          # (step, kernel function, phase, cpu s, wall s)
launched = {}      # id(compiled kernel) -> the object (kept alive so ids are never reused)


def _name(k):
    f = k.func
    return f"{getattr(f, '__module__', '?')}.{getattr(f, '__qualname__', f.__name__)}"


def materialize(self, key=None, args=None, arg_features=None):
    new = (key if key is not None else (self.func, 0, self.autodiff_mode)) not in self.compiled_kernels
    c, w = time.process_time(), time.perf_counter()
    out = _materialize(self, key, args, arg_features)
    if new:
        rows.append((state["step"], _name(self), "ast", time.process_time() - c, time.perf_counter() - w))
    return out


def launch_kernel(self, t_kernel, *args):
    if id(t_kernel) in launched:
        return _launch(self, t_kernel, *args)
    launched[id(t_kernel)] = t_kernel
    c, w = time.process_time(), time.perf_counter()
    out = _launch(self, t_kernel, *args)
    rows.append((state["step"], _name(self), "compile", time.process_time() - c, time.perf_counter() - w))
    return out


K.materialize, K.launch_kernel = materialize, launch_kernel

from crosshand.core.paths import REPO_ROOT
from crosshand.pipeline import run as demo_run
from crosshand.pipeline.config import load_demo_config

out, only, overrides = sys.argv[1], [s for s in sys.argv[2].split(",") if s], sys.argv[3:]
cfg = load_demo_config(str(REPO_ROOT / "configs" / "demo" / "default.yaml"), [f"out={out}", "progress=false", *overrides])
steps = []
for st in demo_run.STEPS:
    if only and st.key not in only:
        continue
    def wrapped(ctx, _st=st):
        state["step"] = _st.key
        try:
            return _st.run(ctx)
        finally:
            state["step"] = "after"
    steps.append(dataclasses.replace(st, run=wrapped))
times = {}
def log(msg):
    print(msg, flush=True)
demo_run.run_demo(cfg, force=bool(only), log=log, steps=steps)
for st in steps:
    p = demo_run.Path(out) / st.key / "step.json"
    if p.is_file():
        rec = json.loads(p.read_text())
        times[st.key] = {"wall_s": rec["wall_s"], "cpu_s": rec["cpu_s"]}
print("PROFILE " + json.dumps({"rows": rows, "steps": times}), flush=True)
"""


def demo_profile(a: argparse.Namespace, overrides: list[str]) -> None:
    """Run the demo steps in a fresh interpreter on empty caches; print the compile time per step
    and per kernel function, most expensive first."""
    from collections import defaultdict

    root = os.path.abspath(a.demo)
    os.makedirs(root, exist_ok=True)
    env = dict(os.environ)
    if not a.warm:
        ti_cache = tempfile.mkdtemp(prefix="ti_cache_", dir=root)
        ch_cache = tempfile.mkdtemp(prefix="crosshand_cache_", dir=root)
        env.update(TI_OFFLINE_CACHE_FILE_PATH=ti_cache, CROSSHAND_CACHE=ch_cache)
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", DEMO_CHILD, os.path.join(root, "demo"), a.steps, *overrides],
                         env=env, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"bench/compile.py --demo: the run failed:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
    line = [x for x in out.stdout.splitlines() if x.startswith("PROFILE ")][-1]
    prof = json.loads(line[len("PROFILE "):])
    print(f"demo steps in one process, {'warm' if a.warm else 'empty'} caches, {time.perf_counter() - t:.0f} s in all, "
          f"load average {os.getloadavg()[0]:.1f}")
    by_step: dict = defaultdict(lambda: defaultdict(lambda: [0, 0.0, 0.0]))
    for step, name, phase, cpu, wall in prof["rows"]:
        g = by_step[step][(name, phase)]
        g[0] += 1
        g[1] += cpu
        g[2] += wall
    for step, groups in by_step.items():
        st = prof["steps"].get(step, {})
        tot = sum(g[1] for g in groups.values())
        copies = sum(g[1] for (n, _), g in groups.items() if n.startswith("taichi."))
        print(f"\n[{step}] step wall {st.get('wall_s', float('nan')):.1f} s, CPU {st.get('cpu_s', float('nan')):.1f} s; "
              f"kernel builds {sum(g[0] for g in groups.values())}, {tot:.1f} CPU s "
              f"(Taichi's own field-copy kernels {copies:.1f} s)")
        for (name, phase), (n, cpu, wall) in sorted(groups.items(), key=lambda kv: -kv[1][1])[:a.top]:
            print(f"  {cpu:7.2f} CPU s {wall:7.2f} wall s  {n:4d} x  {phase:7s} {name}")


def measure(fast: bool, a: argparse.Namespace) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=cache, CROSSHAND_TI_FAST_COMPILE="1" if fast else "0")
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", CHILD, a.arch, a.preset, str(a.substeps)], env=env,
                             capture_output=True, text=True)
        if out.returncode != 0:
            sys.exit(f"bench/compile.py: the {'fast' if fast else 'optimised'} run failed:\n{out.stderr[-2000:]}")
        res = json.loads(out.stdout.strip().splitlines()[-1])
        res["process_s"] = time.perf_counter() - t
        return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--arch", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--preset", default="configs/envs/plasticine_tiny.yaml")
    p.add_argument("--substeps", type=int, default=1500)
    p.add_argument("--demo", default=None, help="profile the demo's kernel builds into this folder")
    p.add_argument("--steps", default="", help="with --demo: comma-separated step keys (default all)")
    p.add_argument("--warm", action="store_true", help="with --demo: keep the caches of the environment")
    p.add_argument("--top", type=int, default=25, help="with --demo: kernel functions shown per step")
    a, overrides = p.parse_known_args()
    if a.demo:
        demo_profile(a, overrides)
        return
    if overrides:
        p.error(f"unknown arguments {overrides}")
    opt = measure(False, a)
    fast = measure(True, a)
    print(f"device {opt['device']}, preset {a.preset}, load average {os.getloadavg()[0]:.1f}")
    for name, r in (("optimised", opt), ("fast compile", fast)):
        print(f"{name:>13}: cold build + first reset {r['cold_build_reset_s']:7.1f} s, "
              f"{a.substeps} substeps {r['step_s']:6.2f} s, process {r['process_s']:6.1f} s")
    print(f"ratios fast / optimised: cold compile {fast['cold_build_reset_s'] / opt['cold_build_reset_s']:.2f}, "
          f"run time {fast['step_s'] / opt['step_s']:.2f}")


if __name__ == "__main__":
    main()
