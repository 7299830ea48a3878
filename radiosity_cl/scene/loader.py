"""``load_file`` / ``load_string`` / ``load_dict``: the scene loader's public API (as Mitsuba 3's).

Why: one entry point per input form, all ending in the same builder (``build.py``), so an XML
file and the equivalent dict give the same :class:`Scene`. The subset and its validation rules
are documented in ``scenes/FORMAT.md``.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import SceneError
from .build import Builder, SceneWarning  # noqa: F401  (SceneWarning re-exported)
from .scene import Scene
from .xml import read_xml

__all__ = ["load_file", "load_string", "load_dict", "SceneWarning"]


def load_file(path, _defines=None, /, **defines) -> Scene:
    """Load a Mitsuba 3 XML scene. *defines* override ``<default>`` parameters (``--define``).

    The overrides may also be passed as one positional mapping (``load_file(path, {"spp": 4})``).
    As in Mitsuba, an override that no attribute of the scene refers to is an error.
    """
    if _defines:
        defines = {**dict(_defines), **defines}
    path = Path(path)
    if path.is_dir():
        raise SceneError(path, "is a directory, not a scene file")
    if not path.is_file():
        raise SceneError(path, "scene file not found")
    if path.suffix.lower() in (".obj", ".ply"):
        # convenience (not Mitsuba): a bare mesh is a one-shape scene with the default material
        if defines:
            raise SceneError(
                path, f"--define has nothing to override in a bare mesh file ({', '.join(defines)})"
            )
        scene = Builder(path, path.parent).build(
            {
                "type": "scene",
                path.stem: {
                    "type": path.suffix.lower()[1:],
                    "filename": path.name,
                    "__source__": (str(path), None),
                },
            }
        )
        scene.path = path
        return scene
    d = read_xml(path, _strs(defines))
    scene = Builder(path, path.parent).build(d)
    scene.path = path
    return scene


def load_string(xml: str, base_dir=None, **defines) -> Scene:
    """Load a scene from XML text; relative file names resolve against *base_dir* (default: cwd)."""
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    d = read_xml(xml, _strs(defines), is_text=True, base_dir=base)
    return Builder("<string>", base).build(d)


def load_dict(d: dict, base_dir=None) -> Scene:
    """Load a Mitsuba-style scene dict (``{"type": "scene", "id": {"type": "rectangle", ...}}``).

    Transforms may be 4x4 numpy arrays, nested lists or ``mitsuba.ScalarTransform4f``; colours
    ``{"type": "rgb", "value": [r, g, b]}`` or numbers; references ``{"type": "ref", "id": ...}``.
    Relative file names resolve against *base_dir* (default: the current directory, as Mitsuba).
    """
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    return Builder("<dict>", base).build(d)


def _strs(defines):
    return {k: (str(v).lower() if isinstance(v, bool) else str(v)) for k, v in defines.items()}
