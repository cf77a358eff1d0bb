"""One registry idiom for materials, effects, hands, models, planners.

    MATERIALS = Registry("material", entry_point_group="crosshand.materials")

    @MATERIALS.register("von_mises")
    class VonMises: ...

    MATERIALS.get("von_mises")      # -> the class
    MATERIALS.get("von_mises_x")    # RegistryError listing the known keys

Config-typed choices (materials and effects inside a YAML scene) are draccus ChoiceRegistry
subclasses; `choice_registry_keys` and `check_choice` give them the same error message.
Out-of-tree plug-ins declare an entry point in their own package:

    [project.entry-points."crosshand.materials"]
    my_clay = "my_pkg.clay"          # importing the module runs its @register decorators
"""
from __future__ import annotations

from importlib import metadata
from typing import Any, Callable, Generic, Iterator, TypeVar

from crosshand.core.errors import RegistryError

T = TypeVar("T")


def load_entry_points(group: str) -> list[str]:
    """Import every module registered under `group`; return their names. Plug-ins register on import."""
    loaded = []
    for ep in metadata.entry_points(group=group):
        ep.load()
        loaded.append(ep.name)
    return loaded


def unknown_key_message(kind: str, key: str, known: list[str]) -> str:
    return f"unknown {kind} {key!r}; known {kind}s: {', '.join(sorted(known)) or '(none)'}"


class Registry(Generic[T]):
    def __init__(self, kind: str, entry_point_group: str | None = None):
        self.kind = kind
        self.entry_point_group = entry_point_group
        self._items: dict[str, T] = {}
        self._plugins_loaded = False

    def register(self, key: str) -> Callable[[T], T]:
        def decorate(obj: T) -> T:
            if key in self._items and self._items[key] is not obj:
                raise RegistryError(f"{self.kind} {key!r} is already registered by {self._items[key]!r}")
            self._items[key] = obj
            return obj

        return decorate

    def add(self, key: str, obj: T) -> T:
        return self.register(key)(obj)

    def _load_plugins(self) -> None:
        if not self._plugins_loaded and self.entry_point_group:
            self._plugins_loaded = True
            load_entry_points(self.entry_point_group)

    def get(self, key: str) -> T:
        if key not in self._items:
            self._load_plugins()
        if key not in self._items:
            raise RegistryError(unknown_key_message(self.kind, key, list(self._items)))
        return self._items[key]

    def keys(self) -> list[str]:
        self._load_plugins()
        return sorted(self._items)

    def __contains__(self, key: str) -> bool:
        self._load_plugins()
        return key in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.keys())


def choice_registry_keys(base: Any) -> list[str]:
    """Known keys of a draccus.ChoiceRegistry base class."""
    return sorted(base.get_known_choices())


def check_choice(base: Any, kind: str, key: str) -> Any:
    """Return the registered draccus choice class for `key` or raise a RegistryError listing keys."""
    known = base.get_known_choices()
    if key not in known:
        raise RegistryError(unknown_key_message(kind, key, list(known)))
    return known[key]
