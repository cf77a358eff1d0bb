"""World-model throughput: the batched flat graph against a per-graph loop of the same network.

    python bench/world_model.py                         # CPU, 300 scenes of ~600 particles
    python bench/world_model.py --device cuda --amp     # GPU, bfloat16 autocast
    python bench/world_model.py --graphs 30 --repeats 2 # quick CPU check

Scenes: a box of jittered grid particles (default 8 x 8 x 6 = 384) and a hand cloud (default 216
particles) touching one face, each scene shifted and turned at random, hand displacements random.
Measured, in the same run on the same scenes and weights:

* rollout step: graph building (radius neighbours, FPS clusters) + network + integration for all
  B scenes at once (``model.step`` on one flat batch), against B calls of ``model.step`` on one
  scene each; the two results are compared (max abs difference printed).
* training step: forward + MSE + backward + AdamW step on the B scenes as one batch, against the
  same per scene with gradients accumulated over the B scenes and one optimiser step; graphs/s.

Each side is timed in alternation, best of --repeats (shared machines are noisy). One line per
measurement with ``ratio=<loop time / batched time>`` and the device name. Goal on an H100: the
batched rollout step for 300 scenes of ~600 particles <= 5 ms.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_device import device_name  # noqa: E402  (bench/ is on sys.path just above)


def make_scenes(B: int, box=(8, 8, 6), n_hand: int = 216, spacing: float = 0.01, seed: int = 0):
    """B scenes as one ParticleBatch (CPU) plus next-object targets (a rigid push, for the loss)."""
    import numpy as np
    import torch

    from crosshand.learn.model import ParticleBatch

    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*(np.arange(n) * spacing for n in box), indexing="ij"), -1).reshape(-1, 3)
    g = g - g.mean(0) + np.array([0, 0, 0.5 * spacing * box[2]])
    half_x = 0.5 * spacing * box[0]
    objs, hands, disps, nexts = [], [], [], []
    for _ in range(B):
        o = g + rng.normal(scale=5e-4, size=g.shape)
        h = rng.normal(size=(n_hand, 3))
        h = 0.02 * h / np.linalg.norm(h, axis=1, keepdims=True) * rng.uniform(0.3, 1.0, (n_hand, 1))
        h += np.array([-half_x - 0.015, 0.0, 0.5 * spacing * box[2]])
        d = np.tile([0.003, 0.0, 0.0], (n_hand, 1)) + rng.normal(scale=5e-4, size=(n_hand, 3))
        a = rng.uniform(0, 2 * np.pi)
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        t = rng.uniform(-0.5, 0.5, 3) * np.array([1, 1, 0])
        objs.append(o @ R.T + t)
        hands.append(h @ R.T + t)
        disps.append(d @ R.T)
        nexts.append((o + np.array([0.002, 0, 0])) @ R.T + t)
    cat = lambda xs: torch.tensor(np.concatenate(xs), dtype=torch.float32)  # noqa: E731
    no, nh = len(g), n_hand
    b = ParticleBatch(obj_pos=cat(objs), obj_batch=torch.arange(B).repeat_interleave(no), hand_pos=cat(hands),
                      hand_disp=cat(disps), hand_batch=torch.arange(B).repeat_interleave(nh), num_graphs=B)
    return b, cat(nexts)


def split(b, nxt):
    import torch

    out = []
    for i in range(b.num_graphs):
        oi, hi = b.obj_batch == i, b.hand_batch == i
        out.append((b.replace(obj_pos=b.obj_pos[oi], obj_batch=torch.zeros(int(oi.sum()), dtype=torch.long, device=oi.device),
                              hand_pos=b.hand_pos[hi], hand_disp=b.hand_disp[hi],
                              hand_batch=torch.zeros(int(hi.sum()), dtype=torch.long, device=hi.device), num_graphs=1),
                    nxt[oi]))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--graphs", type=int, default=300)
    p.add_argument("--box", default="8,8,6", help="object grid (particles per axis)")
    p.add_argument("--hand", type=int, default=216, help="hand particles per scene")
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--steps", default="2,2,2", help="pre,cluster,post propagation steps")
    p.add_argument("--clusters", type=int, default=8)
    p.add_argument("--max-neighbors", type=int, default=16)
    p.add_argument("--amp", action="store_true", help="bfloat16 autocast (CUDA)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    p.add_argument("--profile", action="store_true", help="print the profiler's top kernels of one batched step")
    p.add_argument("--skip-loop-train", action="store_true", help="skip the (slow) per-graph training loop")
    a = p.parse_args(argv)

    import torch

    from crosshand.learn.model import ParticleWorldModel, WorldModelConfig

    if a.threads:
        torch.set_num_threads(a.threads)
    dev = torch.device(a.device)
    if dev.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True  # fp32 matmuls on tensor cores (TF32), as training would
        torch.backends.cudnn.allow_tf32 = True
    pre, clu, post = (int(x) for x in a.steps.split(","))
    cfg = WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=a.max_neighbors, n_clusters=a.clusters,
                           hidden=a.hidden, pre_steps=pre, cluster_steps=clu, post_steps=post)
    torch.manual_seed(0)
    model = ParticleWorldModel(cfg).to(dev)
    model.set_stats({"hand_disp_rms": 0.003, "object_disp_rms": 0.002})
    b_cpu, nxt_cpu = make_scenes(a.graphs, tuple(int(x) for x in a.box.split(",")), a.hand)
    b, nxt = b_cpu.to(dev), nxt_cpu.to(dev)
    singles = split(b, nxt)
    n_nodes = (b.obj_pos.shape[0] + b.hand_pos.shape[0]) / b.num_graphs
    with torch.no_grad():
        g = model.build_graph(b)
    print(f"# bench/world_model.py B={b.num_graphs} nodes/graph={n_nodes:.0f} (object {b.obj_pos.shape[0] // b.num_graphs}, "
          f"hand {b.hand_pos.shape[0] // b.num_graphs}) edges/graph={g.edge_index.shape[1] / b.num_graphs:.0f} "
          f"hidden={cfg.hidden} steps={a.steps} clusters={cfg.n_clusters} amp={a.amp} "
          f"params={sum(p.numel() for p in model.parameters())} device={device_name(a.device)}")

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    def amp():
        return torch.autocast("cuda", dtype=torch.bfloat16) if (a.amp and dev.type == "cuda") else torch.autocast("cpu", enabled=False)

    def timeit(fn, reps):
        best = float("inf")
        for _ in range(reps):
            sync()
            t0 = time.perf_counter()
            fn()
            sync()
            best = min(best, time.perf_counter() - t0)
        return best

    model.eval()

    @torch.no_grad()
    def batched_step():
        with amp():
            return model.step(b)

    @torch.no_grad()
    def loop_step():
        with amp():
            return [model.step(s) for s, _ in singles]

    from crosshand.learn.model.fused import build_slots, fused_supported

    with torch.no_grad():
        fused = fused_supported(model, b)

    @torch.no_grad()
    def graph_only():  # the graph building of the path model.step takes
        with amp():
            return build_slots(model, b) if fused else model.build_graph(b)

    @torch.no_grad()
    def flat_step():
        model.fused = False
        try:
            with amp():
                return model.step(b)
        finally:
            model.fused = True

    batched_step(), loop_step()  # warm-up (kernels, allocator)
    tb, tl = float("inf"), float("inf")
    for _ in range(a.repeats):  # alternate the two sides
        tb = min(tb, timeit(batched_step, 1))
        tl = min(tl, timeit(loop_step, 1))
    tg = timeit(graph_only, a.repeats)
    diff = float((batched_step().float() - torch.cat(loop_step()).float()).abs().max())
    B = b.num_graphs
    path = "fused" if fused else "flat"
    print(f"rollout step  B={B}: batched {tb * 1e3:9.2f} ms ({B / tb:10.1f} graphs/s; {path} path; graph building "
          f"{tg * 1e3:.2f} ms) | per-graph loop {tl * 1e3:9.2f} ms ({B / tl:8.1f} graphs/s) | ratio={tl / tb:.1f} "
          f"| max|diff|={diff:.2e} m | {device_name(a.device)}")
    if fused:
        flat_step()
        tf = timeit(flat_step, a.repeats)
        fdiff = float((batched_step().float() - flat_step().float()).abs().max())
        print(f"rollout step  B={B}: flat-graph path (model.fused=False) {tf * 1e3:9.2f} ms | fused/flat speed-up "
              f"{tf / tb:.1f} | max|fused - flat|={fdiff:.2e} m | {device_name(a.device)}")
    if fused and dev.type == "cuda":
        model.cuda_graphs = True
        for _ in range(3):  # eager (autotune), capture, replay
            batched_step()
        tc = timeit(batched_step, a.repeats)
        cdiff = float((batched_step().float() - torch.cat(loop_step()).float()).abs().max())
        model.cuda_graphs = False
        print(f"rollout step  B={B}: fused path replayed from a CUDA graph (model.cuda_graphs=True) {tc * 1e3:9.2f} ms "
              f"({B / tc:10.1f} graphs/s) | ratio to per-graph loop={tl / tc:.1f} | max|diff|={cdiff:.2e} m "
              f"| {device_name(a.device)}")
    if a.profile:
        from torch.profiler import ProfilerActivity, profile

        acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if dev.type == "cuda" else [])
        with profile(activities=acts) as prof:
            batched_step()
            sync()
        key = "cuda_time_total" if dev.type == "cuda" else "cpu_time_total"
        print(prof.key_averages().table(sort_by=key, row_limit=25))

    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    s2 = model.obj_disp_scale

    def batched_train():
        with amp():
            pred = model(b)
        loss = ((pred.float() - (nxt - b.obj_pos) / s2) ** 2).sum(1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def loop_train():
        opt.zero_grad(set_to_none=True)
        for s, n in singles:
            with amp():
                pred = model(s)
            (((pred.float() - (n - s.obj_pos) / s2) ** 2).sum(1).mean() / B).backward()
        opt.step()

    batched_train()
    reps = max(1, a.repeats // 2)
    ttb = timeit(batched_train, reps)
    if a.skip_loop_train:
        print(f"train step    B={B}: batched {ttb * 1e3:9.2f} ms ({B / ttb:10.1f} graphs/s) | per-graph loop skipped "
              f"| {device_name(a.device)}")
        return 0
    loop_train()
    ttl = timeit(loop_train, reps)
    print(f"train step    B={B}: batched {ttb * 1e3:9.2f} ms ({B / ttb:10.1f} graphs/s) | per-graph loop {ttl * 1e3:9.2f} ms "
          f"({B / ttl:8.1f} graphs/s) | ratio={ttl / ttb:.1f} | {device_name(a.device)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
