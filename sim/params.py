"""Per-scene parameters: declared once, the run-time side shared by materials and effects.

A run-time parameter is a dataclass field declared with `param` (its default, unit, validity
interval and, for effects, the value that turns the effect off):

    E: float = param(1.0e5, "Pa", bounds=(0.0, 1e12))                 # Young's modulus
    rate: float = param(1.0, "1/s", bounds=(0.0, 1e9), off=0.0)      # damping rate

`PARAMS`, `UNITS`, `BOUNDS` and `OFF` of the class are read from that field metadata (a class may
still assign them by hand; the metadata is then ignored for that name).

Every float parameter named in a class's `PARAMS` lives, once the solver builds the object, in a
Taichi field with one value per scene (shape [B] for a scalar, [B, k] for a k-vector). Kernels read
`self.prm.<param>[b]`; Python sets them with `set_param` without recompiling, so a parameter fit can
run many candidates side by side in one batched solve. The dataclass value is the initial value for
every scene.

Derived values: a class may list in `DERIVED` per-scene quantities computed on the host from its
parameters by `derive()` (Lame parameters from E and nu, a normalised gravity vector); they live in
`self.drv.<name>[b]` and are recomputed (float64, then stored float32) on every `set_param`, so a
kernel reads one value per scene instead of recomputing it for every particle or grid node.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, ClassVar, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.sim import field_tree


@dataclass(frozen=True)
class ModelInfo:
    """What a material or effect may know about the static model when it is built."""

    batch: int                       # B, number of independent scenes
    dx: float                        # grid spacing [m]
    lo: tuple[float, float, float]   # world position of grid node (0, 0, 0) [m]
    res: tuple[int, int, int]        # grid nodes per axis
    padding: int                     # cells of the grid border reserved for walls
    dt: float                        # substep [s]

    @property
    def hi(self) -> tuple[float, float, float]:
        """World position of the last grid node [m]."""
        return tuple(self.lo[d] + (self.res[d] - 1) * self.dx for d in range(3))  # type: ignore[return-value]

    @property
    def wall_lo(self) -> tuple[float, float, float]:
        return tuple(self.lo[d] + self.padding * self.dx for d in range(3))  # type: ignore[return-value]

    @property
    def wall_hi(self) -> tuple[float, float, float]:
        return tuple(self.lo[d] + (self.res[d] - 1 - self.padding) * self.dx for d in range(3))  # type: ignore[return-value]


PARAM_KEY = "crosshand.param"  # the dataclass field metadata key that marks a run-time parameter


@dataclass(frozen=True)
class ParamSpec:
    """What `param` records about one run-time parameter."""

    unit: str                                  # SI unit ("-" for dimensionless)
    bounds: tuple[float, float] | None = None  # validity interval, checked on every set
    off: Any = None                            # value that makes an effect a no-op (None: none)
    doc: str = ""


def param(default: Any, unit: str, *, bounds: tuple[float, float] | None = None, off: Any = None,
          doc: str = "") -> Any:
    """A dataclass field that is a per-scene run-time parameter (a float or a float k-vector).

    default: the initial value for every scene (a tuple for a vector; None where `resolve` fills
    it from the model); unit: its SI unit; bounds: (lo, hi) checked on every set; off: the value
    at which the effect does nothing (effects' `off_values()` collects them)."""
    spec = ParamSpec(unit=unit, bounds=None if bounds is None else (float(bounds[0]), float(bounds[1])),
                     off=off, doc=doc)
    if isinstance(default, list):
        value = list(default)
        return dataclasses.field(default_factory=lambda: list(value), metadata={PARAM_KEY: spec})
    return dataclasses.field(default=default, metadata={PARAM_KEY: spec})


_SPECS: dict[type, dict[str, ParamSpec]] = {}


def param_specs(cls: type) -> dict[str, ParamSpec]:
    """{name: ParamSpec} of the `param` fields of a dataclass, in field order (cached per class)."""
    cached = _SPECS.get(cls)
    if cached is not None:
        return cached
    specs: dict[str, ParamSpec] = {}
    if dataclasses.is_dataclass(cls):
        for f in dataclasses.fields(cls):
            spec = f.metadata.get(PARAM_KEY)
            if spec is not None:
                specs[f.name] = spec
    if "__dataclass_fields__" in cls.__dict__:  # the class's own @dataclass ran: final
        _SPECS[cls] = specs
    return specs


class _FromFields:
    """A class attribute read from the `param` metadata (PARAMS, UNITS, BOUNDS, OFF)."""

    def __init__(self, what: str):
        self.what = what

    def __get__(self, obj: Any, owner: type) -> Any:
        specs = param_specs(owner)
        if self.what == "PARAMS":
            return tuple(specs)
        if self.what == "UNITS":
            return {k: s.unit for k, s in specs.items()}
        if self.what == "BOUNDS":
            return {k: s.bounds for k, s in specs.items() if s.bounds is not None}
        return {k: s.off for k, s in specs.items() if s.off is not None}


class ParamHost:
    """Mixin: per-scene Taichi fields for the run-time parameters (the `param` fields).

    Derived from the field metadata (one declaration per parameter):
        PARAMS: names of float (or float-vector) dataclass fields that are run-time parameters
        UNITS:  unit of each parameter (documentation and reports)
        BOUNDS: (lo, hi) validity interval of a parameter, checked on every set
        OFF:    the value of a parameter that turns an effect off
    """

    PARAMS: ClassVar[tuple[str, ...]] = _FromFields("PARAMS")  # type: ignore[assignment]
    UNITS: ClassVar[dict[str, str]] = _FromFields("UNITS")  # type: ignore[assignment]
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = _FromFields("BOUNDS")  # type: ignore[assignment]
    OFF: ClassVar[dict[str, Any]] = _FromFields("OFF")  # type: ignore[assignment]
    DERIVED: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def example(cls) -> "ParamHost":
        """A valid instance for the contract tests (every registered class is checked with it).
        Default: the class's defaults; a class whose defaults are not a usable config (a collider
        set needs shapes) overrides this."""
        return cls()

    def derive(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Per-scene derived quantities from the current parameter values ({param: [B] or [B, k]
        float64}): {name: [B] or [B, k]}, one entry per name in DERIVED. Default: none."""
        return {}

    # set by build(); not dataclass fields, so configs encode and compare without them
    name: str
    batch: int
    prm: SimpleNamespace
    drv: SimpleNamespace

    @property
    def built(self) -> bool:
        return "prm" in self.__dict__

    def check_usable(self) -> None:
        """A clear error instead of a crash once the engine that built this object was destroyed
        (its fields freed: crosshand.sim.field_tree)."""
        if self.__dict__.get("released"):
            from crosshand.core.errors import SimulationError

            raise SimulationError(f"{self.__dict__.get('name', type(self).__name__)}: the solver engine that built "
                                  f"this object was destroyed (its fields are freed); use a new Solver's")

    def resolve(self, info: ModelInfo) -> None:
        """Hook: fill parameters left as None from the model (e.g. wall positions). Default: nothing."""

    def build(self, name: str, info: ModelInfo) -> None:
        """Allocate one field per parameter (B values each), filled with the dataclass value."""
        from crosshand.sim import backend

        ti = backend.require()
        self.resolve(info)
        self.name = name
        self.batch = info.batch
        self.prm = SimpleNamespace()
        self.drv = SimpleNamespace()
        self._host_values: dict[str, np.ndarray] = {}
        values = {}
        for p in self.PARAMS:
            value = np.asarray(getattr(self, p), dtype=np.float64)
            if value.ndim > 1:
                raise ConfigError(f"{name}.{p}: a parameter must be a float or a float vector, got shape {value.shape}")
            setattr(self.prm, p, _per_scene_field(ti, value.shape, info.batch))
            values[p] = np.broadcast_to(value, (info.batch,) + value.shape)
        for d, value in self.derive(values).items():
            setattr(self.drv, d, _per_scene_field(ti, np.shape(value)[1:], info.batch))
        for p in self.PARAMS:
            self.set_param(p, getattr(self, p))

    def rebind(self, config: "ParamHost", info: ModelInfo) -> None:
        """Reuse this built object (and the kernels compiled for it) for a new solver whose config
        object has the same static structure: take over its parameter values. Subclasses holding
        run-time state of their own (a collider's accumulators, poses) extend this to reset it."""
        for p in self.PARAMS:
            setattr(self, p, getattr(config, p))
        self.resolve(info)
        for p in self.PARAMS:
            self.set_param(p, getattr(self, p))

    def static_signature(self) -> tuple:
        """Everything compiled into the kernels: the class and every dataclass field that is not a
        run-time parameter. Two objects with equal signatures can share compiled kernels."""
        import dataclasses

        items = []
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if f.name in self.PARAMS or f.name == "active":
                continue
            items.append((f.name, _hashable(getattr(self, f.name))))
        shapes = tuple((p, np.asarray(getattr(self, p)).shape) for p in self.PARAMS)
        return (type(self).__module__, type(self).__qualname__, tuple(items), shapes)

    def _param_shape(self, p: str) -> tuple[int, ...]:
        if p not in self.PARAMS:
            raise ConfigError(f"{self.__dict__.get('name', type(self).__name__)} has no parameter {p!r}; "
                              f"parameters: {', '.join(self.PARAMS) or '(none)'}")
        return np.asarray(getattr(self, p)).shape

    def set_param(self, p: str, values: Any) -> None:
        """Set parameter p for every scene: a scalar/vector (broadcast) or an array [B] / [B, k]."""
        self.check_usable()
        shape = self._param_shape(p)
        arr = np.asarray(values, dtype=np.float64)
        try:
            arr = np.broadcast_to(arr, (self.batch,) + shape)
        except ValueError:
            raise ConfigError(f"{self.name}.{p}: expected shape {(self.batch,) + shape} (or broadcastable), "
                              f"got {arr.shape}") from None
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{self.name}.{p}: non-finite value {arr.ravel()[~np.isfinite(arr.ravel())][0]}")
        if p in self.BOUNDS:
            lo, hi = self.BOUNDS[p]
            bad = (arr < lo) | (arr > hi)
            if np.any(bad):
                raise ConfigError(f"{self.name}.{p} [{self.UNITS.get(p, '')}] must lie in [{lo}, {hi}]; "
                                  f"got {arr[bad].ravel()[0]} (scene {int(np.argwhere(bad)[0][0])})")
        arr32 = np.ascontiguousarray(arr, dtype=np.float32)
        field_tree.put(getattr(self.prm, p), arr32)
        self._host_values[p] = arr32.astype(np.float64)  # what the kernels see
        if self.DERIVED and len(self._host_values) == len(self.PARAMS):  # all set (build sets them in turn)
            for d, value in self.derive(dict(self._host_values)).items():
                field_tree.put(getattr(self.drv, d), np.ascontiguousarray(
                    np.broadcast_to(value, (self.batch,) + np.shape(value)[1:]), dtype=np.float32))

    def get_param(self, p: str) -> np.ndarray:
        """Current per-scene values, [B] or [B, k] float32: the host's copy of what set_param wrote
        to the device, the only writer of a parameter field (the kernels only read them). Reading the
        field back instead would compile one copy kernel per field (~0.1 s of CPU each, every built
        model, every process); device_values reads the field where that is the point."""
        self._param_shape(p)
        if not self.built:
            raise AttributeError(f"{type(self).__name__}.get_param({p!r}) before build: use value()")
        return self._host_values[p].astype(np.float32)

    def device_values(self, p: str) -> np.ndarray:
        """The parameter field as the kernels see it, read back from the device ([B] or [B, k] float32)."""
        self.check_usable()
        self._param_shape(p)
        return getattr(self.prm, p).to_numpy()

    def value(self, p: str) -> np.ndarray:
        """Per-scene values once built ([B] / [B, k], float64); before build the configured value."""
        if self.built:
            return self.get_param(p).astype(np.float64)
        return np.asarray(getattr(self, p), dtype=np.float64)

    def param_table(self) -> dict[str, np.ndarray]:
        return {p: self.value(p) for p in self.PARAMS}


def _per_scene_field(ti: Any, shape: tuple[int, ...], batch: int) -> Any:
    """[B] f32 field for a scalar, [B] k-vector field for a k-vector (in the engine's field tree,
    crosshand.sim.field_tree)."""
    if len(shape) == 0:
        return field_tree.alloc().field(ti.f32, batch)
    return field_tree.alloc().vector(shape[0], ti.f32, batch)


def _hashable(v: Any) -> Any:
    if isinstance(v, dict):
        return tuple(sorted((k, _hashable(x)) for k, x in v.items()))
    if isinstance(v, (list, tuple)):
        return tuple(_hashable(x) for x in v)
    if isinstance(v, np.ndarray):
        return (v.shape, v.tobytes())
    try:
        hash(v)
        return v
    except TypeError:
        return repr(v)


def check_vector(name: str, value: Sequence[float] | None, n: int = 3) -> None:
    if value is not None and len(value) != n:
        raise ConfigError(f"{name}: expected {n} numbers, got {list(value)}")
