"""`crosshand evaluate --checkpoint model.pt --data <glob> [...]`: one-step and rollout errors."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "evaluate a world-model checkpoint on episodes (MSE/Chamfer/EMD, 95% CI per hand and domain)"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="crosshand evaluate", description=HELP)
    p.add_argument("--checkpoint", required=True, help="a .pt written by crosshand train")
    p.add_argument("--data", action="append", required=True, help="episode file, directory or glob (repeatable)")
    p.add_argument("--horizon", type=int, default=5, help="rollout steps (default 5)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-emd", action="store_true", help="skip the exact EMD (Hungarian, O(N^3))")
    p.add_argument("--out", help="directory for eval.json and eval.md")
    args = p.parse_args(argv)

    from crosshand.core.errors import ConfigError
    from crosshand.learn.checkpoint import load_world_model
    from crosshand.learn.data.episodes import expand_paths, load_episode
    from crosshand.learn.evaluate import evaluate_episodes, format_markdown

    files = [f for pattern in args.data for f in expand_paths(pattern)]
    if not files:
        raise ConfigError(f"--data {args.data} matches no episode files")
    model = load_world_model(args.checkpoint, args.device)
    result = evaluate_episodes(model, [load_episode(f) for f in files], args.horizon, args.device, emd=not args.no_emd)
    md = format_markdown(result)
    print(md)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.json").write_text(json.dumps(result, indent=1))
        (out / "eval.md").write_text(md)
    return 0
