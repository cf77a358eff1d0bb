"""The `procedural` hand generator: uid "procedural/<seed>" -> URDF in the cache -> HandDescription.

uids:  "procedural/7"                         seed 7, default ProceduralHandConfig ranges
       "procedural/7,max_fingers=3"           the same seed with config fields overridden
Any non-negative integer seed works; the same seed and config always give byte-identical files.
"""
from __future__ import annotations

from typing import Any, Optional

from crosshand.core.config import decode_config, parse_overrides
from crosshand.core.errors import ConfigError
from crosshand.robots.description import HandDescription, PDConfig
from crosshand.robots.procedural.generator import ProceduralHandConfig, procedural_hand_spec
from crosshand.robots.registry import register_generator

GENERATOR = "procedural"
VERSION = 1          # bump when the output for the same seed and config changes (cache key)
PROCEDURAL_PD = dict(stiffness=1.0, damping=0.05, force_limit=2.0)   # as the human hand's drives


def parse_uid_arg(arg: Optional[str]) -> tuple[int, ProceduralHandConfig]:
    """'7' or '7,max_fingers=3' -> (7, config). Bad seeds and unknown keys raise ConfigError."""
    if not arg:
        raise ConfigError("procedural hands need a seed: use the uid procedural/<seed>, e.g. procedural/7")
    head, *rest = [s.strip() for s in arg.split(",")]
    if not head.isdigit():
        raise ConfigError(f"procedural hand uid 'procedural/{arg}': the seed {head!r} must be a "
                          f"non-negative integer")
    tree: dict[str, Any] = parse_overrides([r for r in rest if r])
    nested = [k for k, v in tree.items() if isinstance(v, dict)]
    if nested:
        raise ConfigError(f"procedural hand uid 'procedural/{arg}': {nested[0]!r} is not a config field")
    cfg = decode_config(ProceduralHandConfig, tree, source=f"procedural hand uid 'procedural/{arg}'")
    return int(head), cfg


def procedural_description(seed: int, config: ProceduralHandConfig | None = None,
                           uid: str | None = None) -> HandDescription:
    from crosshand.robots.procedural.build import build_hand
    from crosshand.robots.procedural.describe import describe_generated
    from crosshand.robots.procedural.export import export_cached

    cfg = config or ProceduralHandConfig()
    spec = procedural_hand_spec(seed, cfg)
    params = {"seed": int(seed), "config": cfg.as_dict()}
    urdf = export_cached(GENERATOR, VERSION, params, spec.name, lambda: build_hand(spec).model)
    default = cfg == ProceduralHandConfig()
    src = f"generated: procedural seed {seed}" + ("" if default else f" config {params['config']}")
    return describe_generated(uid or f"{GENERATOR}/{seed}", src, spec, urdf, PDConfig(**PROCEDURAL_PD))


@register_generator(GENERATOR)
def procedural(arg: Optional[str]) -> HandDescription:
    seed, cfg = parse_uid_arg(arg)
    return procedural_description(seed, cfg, uid=f"{GENERATOR}/{arg}")
