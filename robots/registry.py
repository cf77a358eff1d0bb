"""The hand registry: uid -> HandDescription -> Hand.

Robot hands are YAML files `configs/hands/<uid>.yaml` (adding one needs no code). Generated hands
plug in as generator functions registered under a key:

    from crosshand.robots.registry import register_generator

    @register_generator("procedural")
    def procedural(arg: str | None) -> HandDescription:   # arg: "7" for uid "procedural/7"
        ...

`get_hand("procedural/7")` calls the generator registered under "procedural" with arg "7";
`get_hand("human")` calls the "human" generator with arg None. The built-in generators live in
crosshand.robots.human and crosshand.robots.procedural and are imported on first use; out-of-tree generators register
through the entry-point group `crosshand.hands`. A YAML path (ending in .yaml) also works as a uid.
"""
from __future__ import annotations

import functools
import importlib
import importlib.util
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Optional

from crosshand.core.paths import REPO_ROOT
from crosshand.core.config import decode_config, read_yaml
from crosshand.core.errors import ConfigError, RegistryError
from crosshand.core.registry import Registry, unknown_key_message

from crosshand.robots.description import HandDescription

if TYPE_CHECKING:
    from crosshand.robots.hand import Hand

HandGenerator = Callable[[Optional[str]], HandDescription]

HAND_GENERATORS: Registry[HandGenerator] = Registry("hand generator", entry_point_group="crosshand.hands")
# Generator key -> the module whose import registers it (imported lazily: generators may be heavy).
BUILTIN_GENERATOR_MODULES = {"human": "crosshand.robots.human", "procedural": "crosshand.robots.procedural"}
# How list_hands shows generator keys that take an argument.
GENERATOR_UID_PATTERNS = {"procedural": "procedural/<seed>"}


def hands_config_dir() -> Path:
    return REPO_ROOT / "configs" / "hands"


def register_generator(key: str) -> Callable[[HandGenerator], HandGenerator]:
    return HAND_GENERATORS.register(key)


def robot_hand_uids() -> list[str]:
    return sorted(p.stem for p in hands_config_dir().glob("*.yaml"))


def load_description_yaml(path: str | Path) -> HandDescription:
    path = Path(path)
    desc = decode_config(HandDescription, read_yaml(path), source=str(path))
    if desc.uid != path.stem and path.parent.resolve() == hands_config_dir().resolve():
        raise ConfigError(f"{path}: uid {desc.uid!r} must equal the file name {path.stem!r}")
    return desc


def _generator(key: str) -> HandGenerator:
    if key not in HAND_GENERATORS and key in BUILTIN_GENERATOR_MODULES:
        try:
            importlib.import_module(BUILTIN_GENERATOR_MODULES[key])
        except ModuleNotFoundError as e:
            if e.name != BUILTIN_GENERATOR_MODULES[key]:
                raise
    return HAND_GENERATORS.get(key)


def get_description(uid: str) -> HandDescription:
    """Description of a hand by uid (robot YAML, generator key[/arg]) or a YAML path."""
    if uid.endswith((".yaml", ".yml")):
        if not Path(uid).is_file():
            raise ConfigError(f"hand description file not found: {uid}")
        return load_description_yaml(uid)
    yaml_path = hands_config_dir() / f"{uid}.yaml"
    if "/" not in uid and yaml_path.is_file():
        return load_description_yaml(yaml_path)
    key, _, arg = uid.partition("/")
    try:
        gen = _generator(key)
    except RegistryError:
        raise RegistryError(unknown_key_message("hand", uid, list_hands())) from None
    desc = gen(arg or None)
    if not isinstance(desc, HandDescription):
        raise RegistryError(f"hand generator {key!r} returned {type(desc).__name__}, not a HandDescription")
    desc.validate()
    return desc


@functools.lru_cache(maxsize=64)
def get_hand(uid: str) -> "Hand":
    """The loaded hand (URDF parsed and checked against the description); cached per uid."""
    from crosshand.robots.hand import Hand

    return Hand(get_description(uid))


def list_hands() -> list[str]:
    """Robot hand uids and generator uids (`procedural/<seed>` for generators taking an argument)."""
    keys = set(HAND_GENERATORS.keys())
    for key, module in BUILTIN_GENERATOR_MODULES.items():
        if key not in keys and importlib.util.find_spec(module.split(".")[0]) is not None:
            try:
                if importlib.util.find_spec(module) is not None:
                    keys.add(key)
            except ModuleNotFoundError:
                pass
    return robot_hand_uids() + sorted(GENERATOR_UID_PATTERNS.get(k, k) for k in keys)
