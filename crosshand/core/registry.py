"""One registry idiom for everything chosen by a key: materials, effects, envs, hands.

A `Registry` maps keys to objects. Entries register with a decorator, an unknown key is a
RegistryError that lists the known keys, and out-of-tree plug-ins register through an entry-point
group: a key that is not known yet makes the registry import the group's plug-in modules first.

    HAND_GENERATORS = Registry("hand generator", entry_point_group="crosshand.hands")

    @HAND_GENERATORS.register("procedural")
    def procedural(arg): ...

    HAND_GENERATORS.get("procedural")   # the function; an unknown key lists the known ones

Config dataclasses chosen in YAML by `type: <key>` (materials, effects, envs) put the same
Registry behind draccus' choice protocol with `RegistryChoice`; the base class names draccus'
`ChoiceType` among its bases (draccus treats only a direct subclass as a choice):

    @dataclass
    class Material(ParamHost, RegistryChoice, ChoiceType,
                   registry=Registry("material", entry_point_group="crosshand.materials")): ...

    @Material.register("von_mises")
    @dataclass
    class VonMises(Material): ...

Decoding `{type: von_mises}` asks the registry, so plug-ins load whenever any command decodes a
config. A plug-in package declares, in its own packaging metadata,

    [project.entry-points."crosshand.materials"]
    my_clay = "my_pkg.clay"          # importing the module runs its @Material.register decorator

(or `"my_pkg.clay:Clay"`: a class that did not register itself is registered under the entry
point's name).
"""
from __future__ import annotations

from importlib import metadata
from typing import Any, Callable, ClassVar, Generic, Iterator, TypeVar

from crosshand.core.errors import RegistryError

T = TypeVar("T")

def load_entry_points(group: str, registry: "Registry[Any] | None" = None) -> list[str]:
    """Import every not yet imported plug-in of `group` and return their names. Plug-ins register
    on import; an entry point naming an object that is not registered is added to `registry`
    under the entry point's name. A plug-in that fails to import is a RegistryError naming it."""
    import sys

    loaded = []
    for ep in metadata.entry_points(group=group):
        value = getattr(ep, "value", "")
        module = getattr(ep, "module", None)
        if module and module in sys.modules and ":" not in value:
            continue  # imported already: its registrations ran
        try:
            obj = ep.load()
        except Exception as e:  # a broken plug-in: say which one, not only the import error
            raise RegistryError(f"plug-in {ep.name!r} = {value!r} of entry-point group {group!r} "
                                f"failed to import: {type(e).__name__}: {e}") from e
        if registry is not None and ":" in value and ep.name not in registry._items \
                and not any(v is obj for v in registry._items.values()):
            registry.add(ep.name, obj)
        loaded.append(ep.name)
    return loaded


def unknown_key_message(kind: str, key: str, known: list[str]) -> str:
    return f"unknown {kind} {key!r}; known {kind}s: {', '.join(sorted(known)) or '(none)'}"


class Registry(Generic[T]):
    """Keys -> objects, with a decorator to register, plug-ins from `entry_point_group`."""

    def __init__(self, kind: str, entry_point_group: str | None = None):
        self.kind = kind
        self.entry_point_group = entry_point_group
        self._items: dict[str, T] = {}

    def register(self, key: str) -> Callable[[T], T]:
        def decorate(obj: T) -> T:
            old = self._items.get(key)
            if old is not None and old is not obj and not _same_definition(old, obj):
                raise RegistryError(f"{self.kind} {key!r} is already registered by {old!r}")
            self._items[key] = obj
            return obj

        return decorate

    def add(self, key: str, obj: T) -> T:
        return self.register(key)(obj)

    def load_plugins(self) -> list[str]:
        """Import the plug-ins of the entry-point group not imported yet (installed since included)."""
        if not self.entry_point_group:
            return []
        return load_entry_points(self.entry_point_group, self)

    def get(self, key: str) -> T:
        if key not in self._items:
            self.load_plugins()
        if key not in self._items:
            raise RegistryError(unknown_key_message(self.kind, key, list(self._items)))
        return self._items[key]

    def items(self) -> dict[str, T]:
        """Every registered entry, plug-ins included."""
        self.load_plugins()
        return dict(self._items)

    def keys(self) -> list[str]:
        return sorted(self.items())

    def key_of(self, obj: Any) -> str:
        for k, v in self._items.items():
            if v is obj:
                return k
        raise RegistryError(f"{obj!r} is not a registered {self.kind}; known {self.kind}s: "
                            f"{', '.join(sorted(self._items)) or '(none)'}")

    def __contains__(self, key: str) -> bool:
        if key not in self._items:
            self.load_plugins()
        return key in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.keys())


def _same_definition(a: Any, b: Any) -> bool:
    """A module imported twice (importlib.reload, a test re-importing a plug-in) re-registers the
    same definition as a new object: that replaces the entry instead of failing."""
    return (getattr(a, "__module__", None), getattr(a, "__qualname__", None)) == \
        (getattr(b, "__module__", None), getattr(b, "__qualname__", None)) and getattr(a, "__module__", None) is not None


class RegistryChoice:
    """draccus' choice protocol (`type: <key>` in YAML) served by a `Registry`.

    Subclass with `registry=Registry(...)` on the base class (and draccus' ChoiceType among its
    bases, see the module docstring); subclasses register with `@Base.register("key")`."""

    REGISTRY: ClassVar[Registry[Any]]

    def __init_subclass__(cls, registry: Registry[Any] | None = None, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        if registry is not None:
            cls.REGISTRY = registry

    @classmethod
    def register(cls, key: str) -> Callable[[type], type]:
        return cls.REGISTRY.register(key)

    @classmethod
    def register_subclass(cls, key: str, choice_type: type | None = None) -> Any:
        """draccus' spelling of `register` (kept so code written for draccus.ChoiceRegistry works)."""
        if choice_type is None:
            return cls.REGISTRY.register(key)
        return cls.REGISTRY.add(key, choice_type)

    # draccus' ChoiceType protocol
    @classmethod
    def get_choice_class(cls, name: str) -> Any:
        return cls.REGISTRY.get(name)

    @classmethod
    def get_known_choices(cls) -> dict[str, Any]:
        return cls.REGISTRY.items()

    @classmethod
    def get_choice_name(cls, subcls: type) -> str:
        try:
            return cls.REGISTRY.key_of(subcls)
        except RegistryError as e:  # draccus asks this of the declared base too, expecting ValueError
            raise ValueError(str(e)) from None

    @classmethod
    def default_choice_name(cls) -> str | None:
        return None

    @property
    def key(self) -> str:
        """The registry key of this object's class (its YAML `type`)."""
        return type(self).REGISTRY.key_of(type(self))


def choice_registry_keys(base: Any) -> list[str]:
    """Known keys of a choice base class (plug-ins included)."""
    return sorted(base.get_known_choices())


def check_choice(base: Any, kind: str, key: str) -> Any:
    """The registered choice class for `key`, or a RegistryError listing the known keys."""
    registry = getattr(base, "REGISTRY", None)
    if isinstance(registry, Registry):
        return registry.get(key)
    known = base.get_known_choices()
    if key not in known:
        raise RegistryError(unknown_key_message(kind, key, list(known)))
    return known[key]
