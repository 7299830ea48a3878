"""numpy dtypes mirroring the structs of ``kernels/*.h``.

Why: a struct is declared once, in a kernel header; its host mirror is registered here with
:func:`struct` (by whichever module owns it), and ``tests/kernels/test_layout.py`` proves every
registered mirror's size and field offsets on every device. Never build a buffer of structs
from a dtype that is not registered here.

Fields are ``(name, numpy type)`` or, for OpenCL vector types, ``(name, base, (n,))``:
``("org", "f4", (4,))`` is a ``float4`` (aligned to 16 bytes, as OpenCL requires).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class StructMirror:
    name: str  # C typedef name
    header: str  # kernels/ header that declares it
    dtype: np.dtype


REGISTRY: dict[str, StructMirror] = {}


def _field_align(ftype: np.dtype) -> int:
    if ftype.subdtype is not None:
        base, shape = ftype.subdtype
        n = int(np.prod(shape))
        if len(shape) == 1 and n in (2, 3, 4, 8, 16):
            return base.itemsize * (4 if n == 3 else n)  # OpenCL vector alignment
        return _field_align(base)
    return ftype.itemsize if ftype.fields is None else ftype.alignment


def struct(name: str, header: str, fields: list[tuple]) -> np.dtype:
    """Register and return the dtype of C struct *name* declared in ``kernels/<header>``."""
    offsets, formats, names = [], [], []
    off = 0
    max_align = 1
    for f in fields:
        ftype = np.dtype(f[1]) if len(f) == 2 else np.dtype((f[1], f[2]))
        align = _field_align(ftype)
        off = (off + align - 1) // align * align
        names.append(f[0])
        formats.append(ftype)
        offsets.append(off)
        off += ftype.itemsize
        max_align = max(max_align, align)
    size = (off + max_align - 1) // max_align * max_align
    dt = np.dtype(dict(names=names, formats=formats, offsets=offsets, itemsize=size, aligned=True))
    REGISTRY[name] = StructMirror(name, header, dt)
    return dt


# {{{ structs of kernels/types.h

HIT = struct("Hit", "types.h", [("t", "f4"), ("prim", "i4"), ("u", "f4"), ("v", "f4")])

# }}}
