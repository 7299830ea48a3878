"""The render methods: one :class:`Method` record each, the one table everything reads.

Why: the renderer (:mod:`.api`), the command lines (``render``, ``profile``, ``bench``), the
benchmark report and the tests' parameter lists all need the same facts about a method (its
kernel define, whether it reads a radiosity solution and which of its values, its defaults).
Kept here, a new method is one record below plus its ``#if`` branch in kernels/render.cl (or a
line there mapping its define onto another method's camera kernel, as ``irradiance-cache`` does).

The methods, as kernels/render.cl implements them:

- ``normals``    a ray-cast debug view of the shading normals
- ``direct``     emission + shadow-ray direct light + specular/glossy chains, no indirect diffuse
- ``two-pass``   direct + rho/pi * H_indirect interpolated from the radiosity mesh (Wallace,
                 Cohen and Greenberg 1987; Sillion and Puech 1989)
- ``rushmeier``  direct + one cos*BRDF secondary ray returning (B - E)/pi where it lands
                 (Rushmeier 1988)
- ``reichert``   direct + rho/pi * a per-point gather over every element (Reichert 1992), the
                 gather a host-driven pass (:mod:`.gather`) after each render launch, plus one
                 secondary ray for the light that arrives by way of non-diffuse surfaces
- ``irradiance-cache``  direct + a final gather at the first diffuse hit (many cosine rays reading
                 (B - E)/pi where they land) computed at sparse cache records and interpolated with
                 their gradients (Ward, Rubinstein and Clear 1988; Ward and Heckbert 1992); the
                 camera kernel is Reichert's (it records the first diffuse hit), the cache a
                 host-driven pass (:mod:`.irrcache`) after each render launch
- ``path``       unbiased path tracing (NEE + MIS + Russian roulette; Veach 1997), the reference

This module imports nothing from OpenCL so that option parsers and report code can read it.
"""

from __future__ import annotations

import dataclasses

from ..errors import RadiosityError

#: longest path of the methods that are not path tracing (their specular/glossy chains)
SPECULAR_DEPTH = 8

#: extra passes a method may ask for; :func:`radiosity_cl.render.api.render` runs them
REICHERT_GATHER = "reichert-gather"
IRRADIANCE_CACHE = "irradiance-cache"


@dataclasses.dataclass(frozen=True)
class Method:
    """One render method."""

    name: str  # the --method value
    define: str  # the kernel define selecting its branch of kernels/render.cl
    needs_solution: bool  # reads a radiosity solution (solved by the render if none is given)
    vertex_key: str | None  # the Solution attribute it interpolates per vertex (None: none)
    spp: int  # default samples per pixel
    shadow_rays: int  # default shadow rays per shading point
    max_depth: int  # default longest path, Mitsuba's meaning (-1 unbounded)
    extra_pass: str | None  # a host-driven pass after each launch (REICHERT_GATHER, ...)
    description: str  # one line for --help
    color: str  # matplotlib colour of its curves in the benchmark plots
    debug: bool = False  # a debug view, not an estimate of the image (left out of bench)


#: every method, in the order of --help, the benchmark's tables and the tests' parameter lists
ALL = (
    Method(
        "normals",
        "RCL_METHOD_NORMALS",
        False,
        None,
        4,
        1,
        SPECULAR_DEPTH,
        None,
        "ray-cast debug view of the shading normals",
        "tab:purple",
        debug=True,
    ),
    Method(
        "direct",
        "RCL_METHOD_DIRECT",
        False,
        None,
        16,
        4,
        SPECULAR_DEPTH,
        None,
        "emission and direct light by shadow rays, no indirect diffuse light",
        "tab:gray",
    ),
    Method(
        "two-pass",
        "RCL_METHOD_TWOPASS",
        True,
        "vertex_H_indirect",
        16,
        4,
        SPECULAR_DEPTH,
        None,
        "direct + indirect irradiance interpolated from the radiosity mesh",
        "tab:blue",
    ),
    Method(
        "rushmeier",
        "RCL_METHOD_RUSHMEIER",
        True,
        "vertex_B_reflected",
        16,
        4,
        SPECULAR_DEPTH,
        None,
        "direct + one secondary ray reading the radiosity where it lands (Rushmeier 1988)",
        "tab:orange",
    ),
    # vertex_B_reflected: the reflected part (B - E) of emitters, which the gather leaves out and
    # the kernel adds along its shadow rays
    Method(
        "reichert",
        "RCL_METHOD_REICHERT",
        True,
        "vertex_B_reflected",
        4,
        4,
        SPECULAR_DEPTH,
        REICHERT_GATHER,
        "direct + a per-pixel gather over all radiosity elements (Reichert 1992)",
        "tab:green",
    ),
    # its define selects reichert's camera kernel (kernels/render.cl): direct light, the emitters'
    # reflected part (B - E) by shadow rays and the first diffuse hit recorded; the gather rays
    # read B - E of everything else
    Method(
        "irradiance-cache",
        "RCL_METHOD_IRRCACHE",
        True,
        "vertex_B_reflected",
        16,
        4,
        SPECULAR_DEPTH,
        IRRADIANCE_CACHE,
        "direct + a final gather at cached points, gradient-interpolated (Ward 1988, 1992; alias irrcache)",
        "tab:cyan",
    ),
    Method(
        "path",
        "RCL_METHOD_PATH",
        False,
        None,
        64,
        1,
        -1,
        None,
        "unbiased path tracer (NEE + MIS + Russian roulette), the reference",
        "tab:red",
    ),
)

METHODS = {m.name: m for m in ALL}
#: short names accepted wherever a method is named
ALIASES = {"irrcache": "irradiance-cache", "ic": "irradiance-cache"}

#: the method ``render`` uses when none is named
DEFAULT = "two-pass"


def get(name: str) -> Method:
    """The record of method *name*; a :class:`RadiosityError` naming the choices if there is none."""
    try:
        return METHODS[ALIASES.get(name, name)]
    except (KeyError, TypeError):
        raise RadiosityError(f"unknown render method {name!r} (choose from {', '.join(METHODS)})") from None


def names(**where) -> tuple[str, ...]:
    """Names of the methods whose fields equal *where*, in registry order, e.g.
    ``names(needs_solution=True)``, ``names(debug=False)``."""
    fields = {f.name for f in dataclasses.fields(Method)}
    bad = sorted(set(where) - fields)
    if bad:
        raise TypeError(f"Method has no field(s) {', '.join(bad)}")
    return tuple(m.name for m in ALL if all(getattr(m, k) == v for k, v in where.items()))
