"""The one program-build path: kernel source + feature defines -> built program, cached.

Why: every kernel variant must come from a small, named set of scene features (so the
number of combinations stays small, and each is logged), and every build must be cached
in-process and on disk, keyed by the full source (headers inlined, so an edit to any
header changes the key), the options, the device and its driver version.

Our own headers (``#include "x.h"``) are inlined with ``#line`` markers, so a build log
still names the real file and line. ``interface.h`` is not a file: its text is generated from
the tables of :mod:`radiosity_cl.device.interface` (codes, flags, kernel parameter lists) and
inlined the same way, so it is part of the key too. pyopencl's random123 headers are reached through
``-I`` (their text is part of the key through the pyopencl version).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
import re
import time
from pathlib import Path

import pyopencl
import pyopencl as cl

from ..errors import KernelBuildError, RadiosityError
from . import interface

log = logging.getLogger(__name__)

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$', re.M)

#: headers generated in memory: name -> function returning the text
GENERATED_HEADERS = {"interface.h": interface.header}


def kernel_dir() -> Path:
    """Where the .cl/.h sources are: the source checkout's top-level ``kernels/`` (also used
    by editable installs) or the installed package data ``radiosity_cl/kernels``."""
    here = Path(__file__).resolve().parent.parent
    for cand in (here.parent / "kernels", here / "kernels"):
        if (cand / "types.h").is_file():
            return cand
    raise KernelBuildError(f"kernel sources not found next to {here} (broken installation?)")


def pyopencl_include_dir() -> Path:

    return Path(pyopencl.__file__).resolve().parent / "cl"


def cache_dir() -> Path:
    base = os.environ.get("RADIOSITY_CL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "radiosity-cl"
    )
    path = Path(base) / "programs"
    path.mkdir(parents=True, exist_ok=True)
    return path


# {{{ scene features -> defines

#: The named features a kernel variant may depend on. Each is one -D define. Keep this short.
FEATURES = {
    "textures": "RCL_HAS_TEXTURES",  # bitmap reflectance lookups
    "glossy": "RCL_HAS_GLOSSY",  # microfacet BSDFs (roughplastic, roughconductor)
    "specular": "RCL_HAS_SPECULAR",  # conductor / dielectric / thindielectric chains
    "motion": "RCL_HAS_MOTION",  # moving triangles (shutter interval)
    "thinlens": "RCL_HAS_THINLENS",  # depth of field
    "lights": "RCL_HAS_LIGHTS",  # point/spot/directional/constant/envmap emitters (lights.h)
    "envmap": "RCL_HAS_ENVMAP",  # an envmap among them
    "lighttree": "RCL_LIGHT_TREE",  # emitters chosen by a light tree (light_tree.h)
}


def scene_features(scene) -> frozenset[str]:
    """The feature set of *scene*: the one function that decides which variant a scene needs."""
    if scene is None:
        return frozenset()
    feats = getattr(scene, "features", None)
    if callable(feats):
        feats = feats()
    feats = frozenset(feats or ())
    unknown = feats - FEATURES.keys()
    if unknown:
        raise RadiosityError(f"unknown scene features {sorted(unknown)}; known: {sorted(FEATURES)}")
    log.info("kernel features for scene: %s", ", ".join(sorted(feats)) or "(none)")
    return feats


def feature_defines(features) -> dict[str, int]:
    return {FEATURES[f]: 1 for f in sorted(features)}


# }}}


def expand_source(name: str, root: Path | None = None, _seen=None) -> str:
    """Return the text of kernel file *name* with our quoted includes inlined once each."""
    root = root or kernel_dir()
    seen = set() if _seen is None else _seen
    path = root / name
    if name in GENERATED_HEADERS:
        text = GENERATED_HEADERS[name]()
    elif not path.is_file():
        raise KernelBuildError(f"kernel source {name!r} not found in {root}")
    else:
        text = path.read_text()

    def repl(m):
        inc = m.group(1)
        if inc in seen:
            return f"/* {inc} already included */"
        seen.add(inc)
        body = expand_source(inc, root, seen)
        return f'#line 1 "{inc}"\n{body}\n#line {text.count(chr(10), 0, m.end()) + 1} "{name}"'

    seen.add(name)
    return f'#line 1 "{name}"\n' + _INCLUDE.sub(repl, text)


def _options(defines: dict | None, extra: tuple[str, ...]) -> list[str]:
    opts = [f"-I{pyopencl_include_dir()}"]
    for k, v in sorted((defines or {}).items()):
        opts.append(f"-D{k}" if v is None else f"-D{k}={v}")
    opts.extend(extra)
    return opts


@dataclasses.dataclass
class BuildRecord:
    file: str
    options: str
    device: str
    seconds: float
    cached: bool  # True: came from the in-process cache (no driver call)


class ProgramCache:
    """Builds programs for one OpenCL context and remembers them.

    ``build("bvh.cl", defines)`` returns a built :class:`pyopencl.Program`. Build times are
    kept in :attr:`records` (``cached`` tells an in-process hit; the first build in a
    process may still be fast when the on-disk cache holds the binary).
    """

    def __init__(self, context: cl.Context):
        self.context = context
        self._programs: dict[tuple, cl.Program] = {}
        self._kernels: dict[tuple, cl.Kernel] = {}
        self.records: list[BuildRecord] = []

    def device_key(self) -> str:
        return "|".join(
            f"{d.platform.name}/{d.vendor}/{d.name}/{d.version}/{d.driver_version}"
            for d in self.context.devices
        )

    def kernel(self, program: cl.Program, name: str) -> cl.Kernel:
        """One :class:`pyopencl.Kernel` per (program, name): ``program.<name>`` creates a new
        kernel object (a driver call) on every access. The program is kept alive with it."""
        key = (program.int_ptr, name)
        hit = self._kernels.get(key)
        if hit is None:
            hit = self._kernels[key] = (program, cl.Kernel(program, name))
        return hit[1]

    def build(self, name: str, defines: dict | None = None, options: tuple[str, ...] = ()) -> cl.Program:
        source = expand_source(name)
        opts = _options(defines, tuple(options))

        key = hashlib.sha256(
            "\0".join([source, " ".join(opts), self.device_key(), pyopencl.VERSION_TEXT]).encode()
        ).hexdigest()
        t0 = time.perf_counter()
        prog = self._programs.get(key)
        cached = prog is not None
        if prog is None:
            try:
                prog = cl.Program(self.context, source).build(options=opts, cache_dir=str(cache_dir()))
            except cl.RuntimeError as exc:  # build failure: the message holds the build log
                raise KernelBuildError(
                    f"failed to build kernel {name} with options {' '.join(opts)}\n{exc}"
                ) from None
            self._programs[key] = prog
        dt = time.perf_counter() - t0
        self.records.append(BuildRecord(name, " ".join(opts), self.device_key(), dt, cached))
        log.debug("built %s (%s) in %.3f s%s", name, " ".join(opts), dt, " [cached]" if cached else "")
        return prog
