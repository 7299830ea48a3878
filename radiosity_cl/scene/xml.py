"""Mitsuba 3 XML (the supported subset) -> the Mitsuba-style scene dict that ``build.py`` reads.

Why: XML and ``load_dict`` must give the same Scene, so XML is first turned into exactly the
dict a user could have passed to ``load_dict`` (plus ``__source__``/``__lines__``/``__tag__``
keys that carry file and line numbers for error messages). This module does the XML-only
work: safe parsing (defusedxml: no entity expansion, no external entities), ``<default>`` and
``$name`` substitution with overrides, ``<include>`` (relative to the including file, cycles
refused), typed property elements and ``<transform>`` operations.
"""

from __future__ import annotations

import re
import xml.sax
from pathlib import Path

import defusedxml.sax
import numpy as np
from defusedxml import DefusedXmlException

from ..errors import SceneError
from . import transforms as tf

#: XML tags that create an object (a nested dict with a 'type').
OBJECT_TAGS = (
    "shape",
    "bsdf",
    "texture",
    "emitter",
    "sensor",
    "film",
    "rfilter",
    "sampler",
    "integrator",
    "medium",
    "phase",
    "volume",
)
#: XML tags that set a property of the enclosing object.
PROPERTY_TAGS = (
    "float",
    "integer",
    "boolean",
    "string",
    "rgb",
    "spectrum",
    "point",
    "vector",
    "transform",
    "ref",
)
MAX_INCLUDE_DEPTH = 32
MAX_XML_BYTES = 64 * 2**20  # a scene description, not a mesh: refuse anything larger

_PARAM = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")
_NUMBER_SPLIT = re.compile(r"[,\s]+")


class _Node:
    __slots__ = ("tag", "attrs", "line", "children")

    def __init__(self, tag, attrs, line):
        self.tag, self.attrs, self.line, self.children = tag, attrs, line, []


class _TreeHandler(xml.sax.handler.ContentHandler):
    def __init__(self):
        super().__init__()
        self.root = None
        self.stack: list[_Node] = []
        self.locator = None

    def setDocumentLocator(self, locator):
        self.locator = locator

    def startElement(self, name, attrs):
        node = _Node(name, dict(attrs.items()), self.locator.getLineNumber() if self.locator else None)
        if self.stack:
            self.stack[-1].children.append(node)
        else:
            self.root = node
        self.stack.append(node)

    def endElement(self, name):
        self.stack.pop()


def _parse_tree(text: bytes | str, path: str) -> _Node:
    handler = _TreeHandler()
    if isinstance(text, str):
        text = text.encode("utf-8")
    if len(text) > MAX_XML_BYTES:
        raise SceneError(path, f"XML file is {len(text)} bytes; refusing more than {MAX_XML_BYTES}")
    try:
        defusedxml.sax.parseString(
            text, handler, forbid_dtd=False, forbid_entities=True, forbid_external=True
        )
    except xml.sax.SAXParseException as exc:
        raise SceneError(
            path,
            f"malformed XML: {exc.getMessage()} (column {exc.getColumnNumber()})",
            line=exc.getLineNumber(),
        ) from None
    except DefusedXmlException as exc:
        raise SceneError(
            path, f"refused XML: {exc} (entities and external references are disabled)"
        ) from None
    if handler.root is None:
        raise SceneError(path, "empty XML document")
    return handler.root


class _XMLReader:
    """Turns parsed XML trees into one Mitsuba-style dict, following includes."""

    def __init__(self, defines: dict[str, str], base_dir: Path | None = None):
        self.base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
        self.params = {k: str(v) for k, v in defines.items()}
        self.defines = set(self.params)
        self.used: set[str] = set()
        self.counter = 0
        self.include_stack: list[Path] = []
        self.warnings: list[str] = []
        self.search_paths: list[Path] = []  # <path value=...> folders, most recent first (as Mitsuba)

    # {{{ helpers

    def err(self, path, node, reason):
        return SceneError(path, reason, line=node.line, element=node.tag)

    def attr(self, path, node, key, required=True, default=None):
        if key not in node.attrs:
            if required:
                raise self.err(path, node, f"missing attribute '{key}'")
            return default
        value = node.attrs[key]

        def sub(m):
            name = m.group(1)
            if name not in self.params:
                raise self.err(
                    path,
                    node,
                    f"undefined parameter ${name} in attribute {key}={value!r} "
                    f'(declare it with <default name="{name}" value=...> or --define)',
                )
            self.used.add(name)
            return self.params[name]

        return _PARAM.sub(sub, value) if "$" in value else value

    def check_attrs(self, path, node, allowed):
        extra = sorted(set(node.attrs) - set(allowed))
        if extra:
            raise self.err(
                path, node, f"unexpected attribute(s) {', '.join(extra)} (allowed: {', '.join(allowed)})"
            )

    def floats(self, path, node, text, what, counts):
        try:
            vals = [float(x) for x in _NUMBER_SPLIT.split(text.strip()) if x != ""]
        except ValueError:
            raise self.err(path, node, f"could not parse {what} {text!r} as numbers") from None
        if len(vals) not in counts:
            raise self.err(
                path,
                node,
                f"{what} {text!r}: expected {' or '.join(map(str, counts))} numbers, got {len(vals)}",
            )
        return vals

    def vec3(self, path, node, allow_value=True, default=0.0, single_ok=False):
        """A 3-vector from value="x,y,z" (or one number when *single_ok*) or x=/y=/z= attributes."""
        if allow_value and "value" in node.attrs:
            if any(k in node.attrs for k in "xyz"):
                raise self.err(path, node, "give either value= or x/y/z, not both")
            v = self.floats(
                path, node, self.attr(path, node, "value"), "value", (1, 3) if single_ok else (3,)
            )
            return v * 3 if len(v) == 1 else v
        out = []
        for k in "xyz":
            s = self.attr(path, node, k, required=False)
            try:
                out.append(default if s is None else float(s))
            except ValueError:
                raise self.err(path, node, f"could not parse {k}={s!r} as a number") from None
        return out

    def auto_key(self, tag):
        self.counter += 1
        return f"_{tag}_{self.counter}"

    # }}}

    def read_file(self, path: Path):
        path = Path(path)
        try:
            if path.stat().st_size > MAX_XML_BYTES:
                raise SceneError(
                    path, f"XML file is {path.stat().st_size} bytes; refusing more than {MAX_XML_BYTES}"
                )
            text = path.read_bytes()
        except OSError as exc:
            raise SceneError(path, f"cannot read scene file: {exc.strerror or exc}") from None
        return self.read_text(text, path)

    def read_text(self, text, path: Path | str):
        root = _parse_tree(text, str(path))
        self.check_root(root, path)
        scene = {"type": "scene", "__source__": (str(path), root.line), "__lines__": {}}
        self.include_stack.append(Path(path).resolve() if isinstance(path, Path) else Path(str(path)))
        self.read_children(root, Path(path), scene, top=True)
        self.include_stack.pop()
        return scene

    def check_root(self, root: _Node, path):
        if root.tag != "scene":
            raise SceneError(
                path, f"the root element must be <scene>, not <{root.tag}>", line=root.line, element=root.tag
            )
        version = root.attrs.get("version")
        if version is None:
            raise SceneError(
                path,
                'missing version attribute in <scene> (write version="3.0.0")',
                line=root.line,
                element="scene",
            )
        if not re.fullmatch(r"[23](\.\d+){0,2}", version.strip()):
            # Mitsuba 3 reads 2.x files as they are (its own test scenes are 2.0.0 / 2.1.0); older
            # ones need its upgrade of renamed parameters, which is not done here
            raise SceneError(
                path,
                f"unsupported scene version {version!r}: only Mitsuba 2 and 3 files "
                '(version="3.x" or "2.x") are read',
                line=root.line,
                element="scene",
            )
        self.check_attrs(path, root, ("version",))

    def include(self, node, path: Path, scene: dict):
        self.check_attrs(path, node, ("filename",))
        name = self.attr(path, node, "filename")
        base = Path(path).parent if str(path) != "<string>" else self.base_dir
        target = base / name
        if not target.is_file() and (self.base_dir / name).is_file():
            target = self.base_dir / name  # Mitsuba's rule: the main scene's folder
        for folder in self.search_paths:
            if not target.is_file() and (folder / name).is_file():
                target = folder / name
        if not target.is_file():
            raise self.err(path, node, f"included file {name!r} not found (looked for {target})")
        resolved = target.resolve()
        if resolved in self.include_stack:
            chain = " -> ".join(str(p.name) for p in self.include_stack + [resolved])
            raise self.err(path, node, f"include cycle: {chain}")
        if len(self.include_stack) >= MAX_INCLUDE_DEPTH:
            raise self.err(path, node, f"includes nested deeper than {MAX_INCLUDE_DEPTH}")
        try:
            text = target.read_bytes()
        except OSError as exc:
            raise self.err(path, node, f"cannot read included file {name!r}: {exc.strerror or exc}") from None
        root = _parse_tree(text, str(target))
        self.check_root(root, target)
        self.include_stack.append(resolved)
        self.read_children(root, target, scene, top=True)
        self.include_stack.pop()

    def read_children(self, node: _Node, path: Path, out: dict, top=False):
        for child in node.children:
            tag = child.tag
            if tag == "default":
                if not top:
                    raise self.err(path, child, "<default> is only allowed directly inside <scene>")
                self.check_attrs(path, child, ("name", "value"))
                name = self.attr(path, child, "name")
                if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
                    raise self.err(path, child, f"invalid parameter name {name!r}")
                value = self.attr(path, child, "value")
                self.params.setdefault(name, value)
            elif tag == "path":
                if not top:
                    raise self.err(path, child, "<path> is only allowed directly inside <scene>")
                self.check_attrs(path, child, ("value",))
                value = self.attr(path, child, "value")
                # Mitsuba resolves it with its file resolver: the including file's folder, the main
                # scene's folder, then the folders of earlier <path> elements
                here = Path(path).parent if str(path) != "<string>" else self.base_dir
                bases = list(dict.fromkeys([here, self.base_dir, *self.search_paths]))
                folder = next(((b / value).resolve() for b in bases if (b / value).is_dir()), None)
                if folder is None:
                    raise self.err(
                        path,
                        child,
                        f"<path> folder {value!r} not found (looked in {', '.join(str(b) for b in bases)})",
                    )
                self.search_paths.insert(0, folder)
                out.setdefault("__paths__", []).insert(0, str(folder))
            elif tag == "include":
                if not top:
                    raise self.err(path, child, "<include> is only allowed directly inside <scene>")
                self.include(child, path, out)
            elif tag in OBJECT_TAGS:
                key, obj = self.read_object(child, path)
                if key in out:
                    raise self.err(path, child, f"duplicate name or id {key!r}")
                out[key] = obj
                out.setdefault("__lines__", {})[key] = child.line
            elif tag in PROPERTY_TAGS:
                if top and tag != "ref":
                    raise self.err(path, child, f"a <{tag}> property cannot appear directly inside <scene>")
                key, value = self.read_property(child, path)
                if key in out:
                    raise self.err(path, child, f"property {key!r} given twice")
                out[key] = value
                out.setdefault("__lines__", {})[key] = child.line
            else:
                raise self.err(path, child, f"unknown or unsupported element <{tag}> (see scenes/FORMAT.md)")

    def read_object(self, node: _Node, path: Path):
        allowed = ("type", "id", "name")
        self.check_attrs(path, node, allowed)
        type_ = self.attr(path, node, "type")
        obj = {"type": type_, "__tag__": node.tag, "__source__": (str(path), node.line), "__lines__": {}}
        oid = self.attr(path, node, "id", required=False)
        name = self.attr(path, node, "name", required=False)
        if oid is not None:
            obj["id"] = oid
        key = name or oid or self.auto_key(node.tag)
        self.read_children(node, path, obj)
        return key, obj

    def read_property(self, node: _Node, path: Path):
        tag = node.tag
        if tag == "ref":
            self.check_attrs(path, node, ("id", "name"))
            rid = self.attr(path, node, "id")
            key = self.attr(path, node, "name", required=False) or self.auto_key("ref")
            return key, {"type": "ref", "id": rid, "__source__": (str(path), node.line)}
        key = self.attr(path, node, "name")
        if tag != "transform" and node.children:
            raise self.err(path, node, f'<{tag} name="{key}"> cannot have child elements')
        if tag == "transform":
            self.check_attrs(path, node, ("name",))
            return key, self.read_transform(node, path)
        if tag in ("point", "vector"):
            self.check_attrs(path, node, ("name", "value", "x", "y", "z"))
            return key, tuple(self.vec3(path, node))
        self.check_attrs(path, node, ("name", "value"))
        value = self.attr(path, node, "value")
        if tag == "float":
            try:
                return key, float(value)
            except ValueError:
                raise self.err(path, node, f"could not parse float value {value!r}") from None
        if tag == "integer":
            try:
                return key, int(value)
            except ValueError:
                raise self.err(path, node, f"could not parse integer value {value!r}") from None
        if tag == "boolean":
            v = value.strip().lower()
            if v not in ("true", "false"):
                raise self.err(
                    path, node, f'could not parse boolean value {value!r}: must be "true" or "false"'
                )
            return key, v == "true"
        if tag == "string":
            return key, value
        if tag == "rgb":
            v = self.floats(path, node, value, "RGB value", (1, 3))
            return key, {
                "type": "rgb",
                "value": v * 3 if len(v) == 1 else v,
                "__source__": (str(path), node.line),
            }
        if tag == "spectrum":
            src = (str(path), node.line)
            if ":" not in value:
                v = self.floats(
                    path, node, value, "spectrum value (a constant or wavelength:value pairs)", (1,)
                )
                return key, {"type": "spectrum", "value": v[0], "__source__": src}
            return key, {
                "type": "spectrum",
                "value": self.sampled_spectrum(path, node, value),
                "__source__": src,
            }
        raise self.err(path, node, f"unsupported property element <{tag}>")  # pragma: no cover

    def sampled_spectrum(self, path, node, text) -> list[tuple[float, float]]:
        """``"400:0.1, 500:0.3"`` -> [(400.0, 0.1), (500.0, 0.3)] (Mitsuba's irregular spectrum)."""
        pairs = []
        for tok in (t for t in re.split(r"\s*,\s*|\s+", text.strip()) if t):
            w, sep, v = tok.partition(":")
            try:
                if not sep:
                    raise ValueError
                pairs.append((float(w), float(v)))
            except ValueError:
                raise self.err(
                    path, node, f"spectrum {text[:60]!r}: {tok!r} is not wavelength:value"
                ) from None
        wl = [w for w, _ in pairs]
        if len(pairs) < 2 or any(b <= a for a, b in zip(wl, wl[1:])):
            raise self.err(
                path, node, "a sampled spectrum needs at least two wavelengths in increasing order"
            )
        if not all(np.isfinite(x) for pair in pairs for x in pair):
            raise self.err(path, node, "spectrum values must be finite")
        return pairs

    def read_transform(self, node: _Node, path: Path) -> np.ndarray:
        m = np.eye(4)
        for op in node.children:
            try:
                if op.children:
                    raise self.err(path, op, f"<{op.tag}> cannot have child elements")
                if op.tag == "translate":
                    self.check_attrs(path, op, ("value", "x", "y", "z"))
                    step = tf.translate(self.vec3(path, op, default=0.0))
                elif op.tag == "scale":
                    self.check_attrs(path, op, ("value", "x", "y", "z"))
                    step = tf.scale(self.vec3(path, op, default=1.0, single_ok=True))
                elif op.tag == "rotate":
                    self.check_attrs(path, op, ("value", "x", "y", "z", "angle"))
                    axis = self.vec3(path, op, default=0.0)
                    angle = self.attr(path, op, "angle")
                    try:
                        angle = float(angle)
                    except ValueError:
                        raise self.err(path, op, f"could not parse angle {angle!r}") from None
                    step = tf.rotate(axis, angle)
                    if abs(np.linalg.norm(axis) - 1) > 1e-6:
                        self.warnings.append(
                            f"{path}:{op.line}: <rotate> axis {axis} is not a unit vector: like "
                            "Mitsuba, the axis is used as given, which scales and shears"
                        )
                elif op.tag == "matrix":
                    self.check_attrs(path, op, ("value",))
                    step = tf.as_matrix(
                        self.floats(path, op, self.attr(path, op, "value"), "matrix", (9, 16))
                    )
                elif op.tag == "lookat":
                    self.check_attrs(path, op, ("origin", "target", "up"))
                    o = self.floats(path, op, self.attr(path, op, "origin"), "origin", (3,))
                    t = self.floats(path, op, self.attr(path, op, "target"), "target", (3,))
                    up = self.attr(path, op, "up", required=False)
                    up = None if up is None else self.floats(path, op, up, "up", (3,))
                    step = tf.look_at(o, t, up)
                else:
                    raise self.err(
                        path,
                        op,
                        f"unknown transform operation <{op.tag}> "
                        "(supported: translate, rotate, scale, matrix, lookat)",
                    )
            except ValueError as exc:
                raise self.err(path, op, str(exc)) from None
            m = step @ m
        if not np.all(np.isfinite(m)):
            raise self.err(path, node, "transform has non-finite entries")
        return m


def read_xml(source, defines: dict | None = None, is_text=False, path_hint=None, base_dir=None) -> dict:
    """Parse a scene (file path, or XML text when *is_text*) into a Mitsuba-style dict.

    *base_dir*: the main scene's folder (default: the file's folder, or cwd for text).
    """
    if base_dir is None and not is_text:
        base_dir = Path(source).parent
    reader = _XMLReader(defines or {}, base_dir)
    if is_text:
        d = reader.read_text(source, Path(path_hint) if path_hint else "<string>")
        where = path_hint or "<string>"
    else:
        d = reader.read_file(Path(source))
        where = str(source)
    unused = sorted(reader.defines - reader.used)
    if unused:
        raise SceneError(
            where,
            "unused parameter(s) given by --define / keyword: "
            + ", ".join(f"${k}={reader.params[k]}" for k in unused)
            + " (no attribute in the scene refers to them)",
        )
    if reader.warnings:
        d["__warnings__"] = reader.warnings
    return d
