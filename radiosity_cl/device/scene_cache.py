"""What a :class:`~radiosity_cl.context.Context` keeps on its device for the scenes and
solutions it has worked on: the BVH, the render kernels' scene buffers and Reichert's gather
elements.

Why: uploading a large scene costs more than a small render's kernels, so every render,
radiosity pass and gather reuses the buffers of the scene object it was given. The cache lives
in the context, not in the scene or solution objects: those stay plain host data (no hidden
attributes, nothing to copy or pickle by accident), and the device memory goes with the context.

Entries are held per object identity and dropped when the object is collected (scenes and
solutions are dataclasses, unhashable, so a ``WeakKeyDictionary`` cannot hold them). Each entry
carries the key it was built for (array identities, a fingerprint of the values: see the callers
in geometry/raycast.py, render/buffers.py and render/gather.py); a lookup under another key misses,
and the caller rebuilds and stores over it. Objects that cannot be weakly referenced
(``types.SimpleNamespace`` stand-ins in tests) are not cached: every call builds afresh.

``DeviceScene`` holds no reference to its context, so the context (and with it its buffers) is
freed as soon as its last user lets go of it.
"""

from __future__ import annotations

import weakref

#: the kinds of entry, one map each
KINDS = ("bvh", "scene_buffers", "gather", "lightcut")


class IdentityWeakMap:
    """object -> value by identity, without keeping the object alive."""

    def __init__(self):
        self._d = {}

    def get(self, obj, default=None):
        entry = self._d.get(id(obj))
        if entry is None or entry[0]() is not obj:
            return default
        return entry[1]

    def set(self, obj, value) -> bool:
        """Store *value* for *obj*; False (nothing stored) if *obj* cannot be weakly referenced."""
        oid, d = id(obj), self._d

        def drop(ref):
            entry = d.get(oid)
            if entry is not None and entry[0] is ref:
                del d[oid]

        try:
            ref = weakref.ref(obj, drop)
        except TypeError:
            return False
        d[oid] = (ref, value)
        return True

    def pop(self, obj, default=None):
        value = self.get(obj, default)
        if value is not default:
            del self._d[id(obj)]
        return value

    def __len__(self):
        return sum(1 for ref, _ in self._d.values() if ref() is not None)


class DeviceScene:
    """The device residency of one context: ``get(kind, obj, key)`` / ``put(kind, obj, key, value)``
    for the kinds in :data:`KINDS`, ``kind`` naming what is cached (BVH, scene buffers, gather
    elements), ``obj`` the scene or solution it belongs to, ``key`` what it was built from."""

    def __init__(self):
        self._maps = {k: IdentityWeakMap() for k in KINDS}

    def get(self, kind: str, obj, key):
        """The value stored for *obj* under *key*, or None (none stored, or for another key)."""
        hit = self._maps[kind].get(obj)
        if hit is not None and hit[0] == key:
            return hit[1]
        return None

    def put(self, kind: str, obj, key, value):
        """Store *value* for *obj* under *key* (replacing what it had) and return *value*."""
        self._maps[kind].set(obj, (key, value))
        return value

    def drop(self, obj):
        """Forget everything held for *obj* (its buffers are freed once no launch uses them)."""
        for m in self._maps.values():
            m.pop(obj)

    def holds(self, kind: str, obj) -> bool:
        return self._maps[kind].get(obj) is not None

    def __repr__(self):
        return "DeviceScene(" + ", ".join(f"{k}: {len(m)}" for k, m in self._maps.items()) + ")"
