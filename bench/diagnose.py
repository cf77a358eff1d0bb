"""The hidden-effect diagnosis benchmark (DIAGNOSE.md's figures), one `name=value` line each.

    .venv/bin/python bench/diagnose.py --size tiny  --out runs/diagnose_bench_tiny    # 6 datasets
    .venv/bin/python bench/diagnose.py --size tiny_levels --out runs/diagnose_bench_tiny_levels   # 11
    .venv/bin/python bench/diagnose.py --size small --out runs/diagnose_bench_small   # 42 datasets
    .venv/bin/python bench/diagnose.py --size full  --arch cuda                        # 126 datasets

The same as `crosshand diagnose bench`. Resumable: finished datasets are kept in <out>/results.json;
a dataset that raised is recorded there with its error (a miss in every figure it enters, a FAILED
row in <out>/datasets.md) and tried again on resume.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", default="tiny", choices=["tiny", "tiny_levels", "small", "full"])
    p.add_argument("--out", default=None)
    p.add_argument("--model", default=None, help="base model YAML (default configs/diagnose/tiny.yaml)")
    p.add_argument("--arch", default="cpu", choices=["auto", "cpu", "cuda"])
    args = p.parse_args()
    from crosshand.sim import backend

    backend.init(args.arch)
    from crosshand.diagnose.benchmark.run import run_benchmark

    out = Path(args.out or f"runs/diagnose_bench_{args.size}")
    for line in run_benchmark(args.size, out, args.model):
        print(line, flush=True)


if __name__ == "__main__":
    main()
