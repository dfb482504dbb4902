"""In-memory checkpoints of a live Simulation, so that the viewer's reset is instant.

A new :class:`~vipfluid.Simulation` compiles its Taichi kernels again at its first step (the
kernels of ``@ti.data_oriented`` objects are specialised per instance and per field): on two CPU
cores that is 5-30 s for the adaptive methods. Instead, the viewer takes a :class:`Checkpoint`
of each simulation right after building it and resets by restoring it.

What a checkpoint holds: first every per-particle field, by walking the particles' one field
registry (``particles.fields``, docs/decisions/field-registry.md), whoever owns the field; then,
found by walking the object graph from the simulation, for every object
of a ``vipfluid`` class (renderers, scenes, configs and gaze sources excluded: they are either
per-frame scratch or immutable), a copy of its attribute dict (numbers, strings, numpy arrays,
random generators, lists, dicts, deques copied; references to other ``vipfluid`` objects and to
Taichi fields kept) and the contents of every Taichi field and ndarray it references.
Restoring puts the attribute dicts back and copies the field contents back into the same fields.
An attribute created after the checkpoint (a lazily allocated buffer) is dropped on restore and
re-created when next needed. The registry itself (which fields, their rules) is configuration
that compiled kernels depend on: it is not rolled back, and a field registered after the
checkpoint makes :meth:`Checkpoint.restore` refuse (it has no recorded contents). The
registry's permutation scratch is not recorded (always written before it is read).

``tests/test_viewer.py`` checks that a restored simulation replays the same frames bit for bit
(the CPU backend is deterministic), which catches state this walk misses.
"""
from __future__ import annotations  # no Taichi kernels in this module

import copy
from collections import deque

import numpy as np

_SKIP_MODULES = ("vipfluid.render.", "vipfluid.gaze.", "vipfluid.scenes", "vipfluid.config", "vipfluid.viewer.")


def _is_taichi_data(v) -> bool:
    import taichi as ti
    return isinstance(v, (ti.Field, ti.Ndarray))


def _is_vipfluid_object(v) -> bool:
    mod = type(v).__module__ or ""
    if not mod.startswith("vipfluid.") or any(mod.startswith(m) for m in _SKIP_MODULES):
        return False
    if isinstance(v, type):
        return False
    try:
        from pydantic import BaseModel
        if isinstance(v, BaseModel):
            return False
    except ImportError:  # pragma: no cover
        pass
    return hasattr(v, "__dict__")


class Checkpoint:
    """``Checkpoint(sim)`` records the state now; :meth:`restore` puts it back."""

    def __init__(self, root):
        from ..solver.particles import FieldRegistry, ParticleField

        self.root = root
        self._dicts: list[tuple[object, dict]] = []
        self._fields: list[tuple[object, np.ndarray]] = []
        self._registries: list[tuple[object, list[int]]] = []
        self.particle_fields: list[str] = []     # names of the per-particle fields recorded
        seen_obj: set[int] = set()
        seen_field: set[int] = set()
        particles = getattr(root, "particles", None)
        stack = [root]
        if isinstance(getattr(particles, "fields", None), FieldRegistry):
            stack.append(particles.fields)       # popped first: the registry before the graph
        while stack:
            obj = stack.pop()
            if id(obj) in seen_obj:
                continue
            seen_obj.add(id(obj))
            if isinstance(obj, FieldRegistry):
                # every per-particle field, by name; the registry and its entries are not rolled back
                for e in obj:
                    seen_obj.add(id(e))
                    seen_field.add(id(e.scratch))
                    self._copy_value(e.field, stack, seen_field)
                    self.particle_fields.append(e.name)
                self._registries.append((obj, [id(e.field) for e in obj]))
                for cb in obj.on_permute:          # the owners of the bookkeeping it calls
                    owner = getattr(cb, "__self__", None)
                    if _is_vipfluid_object(owner):
                        stack.append(owner)
                continue
            if isinstance(obj, ParticleField):
                continue
            saved = {}
            for k, v in vars(obj).items():
                saved[k] = self._copy_value(v, stack, seen_field)
            self._dicts.append((obj, saved))

    def _copy_value(self, v, stack, seen_field):
        if _is_taichi_data(v):
            if id(v) not in seen_field:
                seen_field.add(id(v))
                self._fields.append((v, v.to_numpy()))
            return v
        if _is_vipfluid_object(v):
            stack.append(v)
            return v
        if isinstance(v, np.ndarray):
            return v.copy()
        if isinstance(v, np.random.Generator):
            return copy.deepcopy(v)
        if isinstance(v, list):
            return [self._copy_value(x, stack, seen_field) for x in v]
        if isinstance(v, tuple) and not hasattr(v, "_fields"):
            return tuple(self._copy_value(x, stack, seen_field) for x in v)
        if isinstance(v, dict):
            return {k: self._copy_value(x, stack, seen_field) for k, x in v.items()}
        if isinstance(v, (set, deque)):
            return copy.deepcopy(v)
        return v            # numbers, strings, None, immutable configs, functions, other objects

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for _, a in self._fields)

    def restore(self) -> None:
        """Put the recorded state back (the same objects and fields, their old contents)."""
        for reg, ids in self._registries:
            now = [id(e.field) for e in reg]
            if now != ids:
                new = [e.name for e in reg if id(e.field) not in ids]
                raise RuntimeError(f"Checkpoint.restore: per-particle fields registered after the checkpoint: {new}")
        for obj, saved in self._dicts:
            # copied again, so that the checkpoint survives the restored run mutating lists / arrays
            fresh = {k: _recopy(v) for k, v in saved.items()}
            d = vars(obj)
            d.clear()
            d.update(fresh)
        for f, a in self._fields:
            f.from_numpy(a)


def _recopy(v):
    if _is_taichi_data(v) or _is_vipfluid_object(v):
        return v
    if isinstance(v, np.ndarray):
        return v.copy()
    if isinstance(v, np.random.Generator):
        return copy.deepcopy(v)
    if isinstance(v, list):
        return [_recopy(x) for x in v]
    if isinstance(v, tuple) and not hasattr(v, "_fields"):
        return tuple(_recopy(x) for x in v)
    if isinstance(v, dict):
        return {k: _recopy(x) for k, x in v.items()}
    if isinstance(v, (set, deque)):
        return copy.deepcopy(v)
    return v
