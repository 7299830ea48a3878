"""radiosity-cl: two-pass global illumination in OpenCL.

Monte Carlo form factors + Jacobi radiosity as the first pass; direct, two-pass, Rushmeier,
Reichert and path-traced reconstructions as the second. See README.md.
"""

from .errors import DeviceError, KernelBuildError, RadiosityError, SceneError, SolutionError  # noqa: F401

__version__ = "0.1.0"


def __getattr__(name):
    # Lazy imports keep `import radiosity_cl` cheap and free of OpenCL initialisation.
    if name == "Context":
        from .context import Context  # noqa: PLC0415 (see above)

        return Context
    if name in ("load_file", "load_dict", "load_string"):
        from .scene import loader  # noqa: PLC0415 (see above)

        return getattr(loader, name)
    raise AttributeError(name)
