"""One Taichi field tree (SNodeTree) per solver engine, destroyed when the engine is given up.

Taichi's LLVM backends (CPU, CUDA) hold at most 512 field trees per process and crash on the 513th.
`ti.field(..., shape=...)` places a field under Taichi's implicit root, and every write or kernel
launch after new fields were declared materialises them as one more tree that nothing can free.
An engine built that way (fields and first writes interleaved) made ~12 trees and kept them.

Here an engine's fields go into ONE `ti.FieldsBuilder`: within `collect(...)`, `alloc()` hands out
this tree, whose `field` / `vector` / `matrix` place into the builder, and `put` / `fill` queue the
first writes until the builder is finalised at the end of the block (a field of an unfinalised
builder cannot be written). `FieldTree.destroy()` frees the tree; Taichi hands the freed tree id
to the next tree it makes (checked on Taichi 1.7.4: 600 trees made and destroyed in turn reused one
id), so a process may build and give up any number of engines.

Destroying a tree makes Taichi drop the compiled code of EVERY kernel of the process (its fields'
addresses are baked into the code): live engines recompile (Taichi's offline cache makes that a
load) at their next launch. The pool therefore destroys trees in batches, only when trees run low.

Outside `collect` (code that builds a material, an effect or an SDF store on its own), `alloc()`
hands out the implicit root: fields as `ti.field(shape=...)` and writes done at once.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Callable, Iterator

import numpy as np

from crosshand.core.errors import SimulationError

# tree ids this process destroyed and Taichi has not handed out again, in Taichi's order (a stack:
# the last freed id is reused first). Trees made under the implicit root reuse them unseen; the
# next tree made here resynchronises (see _note_new_tree).
_FREE_IDS: list[int] = []
_CURRENT: list["FieldTree"] = []   # innermost collect() last
_PENDING: dict[int, "FieldTree"] = {}  # id(field) -> the unfinalised tree that holds it


def _ti():
    from crosshand.sim import backend

    return backend.require()


class FieldTree:
    """Fields of one engine in one SNodeTree. Allocate, then `finalize()` (runs the queued writes),
    then use; `destroy()` frees the memory, and the fields must never be touched again."""

    def __init__(self, what: str):
        ti = _ti()
        self.what = what
        self._builder = ti.FieldsBuilder()
        self._writes: list[Callable[[], None]] = []
        self._fields: list[Any] = []
        self._tree: Any = None
        self.destroyed = False
        self.tree_id: int | None = None

    # ---- allocation (before finalize) -----------------------------------------------------------
    def _place(self, f: Any, shape: Any) -> Any:
        if self._tree is not None or self.destroyed:
            raise SimulationError(f"{self.what}: its field tree is already finalised; no field can be added")
        ti = _ti()
        shape = (int(shape),) if isinstance(shape, (int, np.integer)) else tuple(int(s) for s in shape)
        # the same placement as ti.field(shape=...): one dense node over every axis
        self._builder.dense(ti.axes(*range(len(shape))), shape).place(f)
        self._fields.append(f)
        _PENDING[id(f)] = self
        return f

    def field(self, dtype: Any, shape: Any) -> Any:
        return self._place(_ti().field(dtype), shape)

    def vector(self, n: int, dtype: Any, shape: Any) -> Any:
        return self._place(_ti().Vector.field(n, dtype), shape)

    def matrix(self, n: int, m: int, dtype: Any, shape: Any) -> Any:
        return self._place(_ti().Matrix.field(n, m, dtype), shape)

    def when_ready(self, fn: Callable[[], None]) -> None:
        """Run fn once the tree is finalised (at once if it is)."""
        if self._tree is None:
            self._writes.append(fn)
        else:
            fn()

    # ---- life cycle -----------------------------------------------------------------------------
    @property
    def finalized(self) -> bool:
        return self._tree is not None

    def finalize(self) -> None:
        """Build the tree (one Taichi tree id) and run the queued first writes in their order."""
        if self.destroyed:
            raise SimulationError(f"{self.what}: its field tree was destroyed")
        if self._tree is not None:
            return
        self._build()
        writes, self._writes = self._writes, []
        for fn in writes:
            fn()

    def _build(self) -> None:
        """Finalise the builder into a Taichi tree and note its id; its fields stop queueing writes."""
        before = _tree_count()
        self._tree = self._builder.finalize(raise_warning=False)
        self.tree_id = int(self._tree.id)
        _note_new_tree(self.tree_id, before)
        for f in self._fields:
            _PENDING.pop(id(f), None)

    def destroy(self) -> None:
        """Free the tree (its id goes back to Taichi). Taichi then drops every compiled kernel of
        the process; kernels that read these fields must never run again."""
        if self.destroyed:
            return
        if self._tree is None:  # an aborted build: a builder Taichi still tracks must be finalised
            self._build()
        self._tree.destroy()
        self.destroyed = True
        self._fields = []
        self._writes = []
        _FREE_IDS.append(self.tree_id)


class _ImplicitRoot:
    """alloc() outside collect(): Taichi's implicit root, writes at once."""

    @staticmethod
    def field(dtype: Any, shape: Any) -> Any:
        return _ti().field(dtype, shape=shape)

    @staticmethod
    def vector(n: int, dtype: Any, shape: Any) -> Any:
        return _ti().Vector.field(n, dtype, shape=shape)

    @staticmethod
    def matrix(n: int, m: int, dtype: Any, shape: Any) -> Any:
        return _ti().Matrix.field(n, m, dtype, shape=shape)

    @staticmethod
    def when_ready(fn: Callable[[], None]) -> None:
        fn()


def alloc() -> "FieldTree | _ImplicitRoot":
    """Where a field declared now goes: the innermost collect()'s tree, else the implicit root."""
    return _CURRENT[-1] if _CURRENT else _ImplicitRoot()


def _when_ready(f: Any, write: Callable[[], None]) -> None:
    """Run a write to field f now, or queue it until f's tree is finalised."""
    tree = _PENDING.get(id(f))
    if tree is None:
        write()
    else:
        tree.when_ready(write)


def put(f: Any, array: Any) -> None:
    """f.from_numpy(array), queued while f's tree is not finalised."""
    _when_ready(f, lambda: f.from_numpy(array))


def fill(f: Any, value: Any) -> None:
    """f.fill(value), queued while f's tree is not finalised."""
    _when_ready(f, lambda: f.fill(value))


@contextmanager
def collect(what: str) -> Iterator[FieldTree]:
    """Fields declared through alloc() within the block go into one new tree, finalised (queued
    writes run) on leaving the block; if the block raises, the tree is destroyed."""
    _settle_implicit_root()
    tree = FieldTree(what)
    _CURRENT.append(tree)
    try:
        yield tree
        _CURRENT.pop()
        tree.finalize()
    except BaseException:
        if _CURRENT and _CURRENT[-1] is tree:
            _CURRENT.pop()
        tree.destroy()
        raise


def _settle_implicit_root() -> None:
    """Materialise fields declared under the implicit root before a collect(), so that none of them
    ends in a tree of ours (and is destroyed with it), and so that Taichi's first, forced
    materialisation is not one of our trees."""
    from taichi.lang import impl

    impl.get_runtime().materialize()


def _tree_count() -> int:
    from taichi.lang import impl

    return int(impl.get_runtime().prog.get_snode_tree_size())


def _note_new_tree(tree_id: int, count_before: int) -> None:
    """Keep _FREE_IDS in step with Taichi's stack of free ids after it made tree `tree_id`."""
    if tree_id >= count_before:  # a new id: Taichi's free stack was empty
        _FREE_IDS.clear()
    elif tree_id in _FREE_IDS:
        # ids above it on the stack were taken by trees made under the implicit root meanwhile
        del _FREE_IDS[_FREE_IDS.index(tree_id):]


# Taichi's limit, and the headroom kept below it: when the live trees pass LIMIT - HEADROOM the
# engine pool destroys free engines; what it cannot free is the trees of engines that live solvers
# hold, and fields made outside an engine (Taichi's implicit root), for which check_field_tree_budget
# raises a clear error before Taichi's crash.
FIELD_TREE_LIMIT = 512
FIELD_TREE_HEADROOM = 32


def free_tree_ids() -> int:
    """Destroyed tree ids Taichi will hand out again (an upper bound: implicit-root trees made
    since the last tree of ours may have taken some)."""
    return len(_FREE_IDS)


def field_trees() -> int:
    """Field trees this process holds now: Taichi's high-water mark less the ids freed for reuse
    (0 before Taichi is initialised)."""
    from crosshand.sim import backend

    if not backend.initialized():
        return 0
    return _tree_count() - len(_FREE_IDS)


def check_field_tree_budget(what: str) -> None:
    """A clear error, before Taichi's crash, when too few field trees are left to build `what`."""
    n = field_trees()
    if n > FIELD_TREE_LIMIT - FIELD_TREE_HEADROOM:
        raise SimulationError(
            f"{what}: this process holds {n} of Taichi's {FIELD_TREE_LIMIT} field trees, in solver engines "
            f"that live solvers hold (one tree each) or fields made outside an engine; building another "
            f"could crash the process. Close solvers you are done with (solver.close()), build fewer "
            f"distinct models at once (same sizes and structure reuse a model), or run the work in "
            f"several processes")
