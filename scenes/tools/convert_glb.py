"""Convert a shared GLB scene (one node per material group) + materials.json + camera.json into the
supported Mitsuba 3 XML subset: scene.xml, meshes/<group>.ply (binary little-endian, positions, normals,
UVs) and the textures it uses, plus README.md listing every material mapping.

Why: the bathroom and the Modern Hall come as pbrt-v4 scenes converted to GLB (world space, merged per
material) with the exact pbrt material parameters in materials.json; the GLB's own material colours are 8-bit
quantised, so materials are taken from materials.json only. The same scene.xml must render in Mitsuba 3 and in
radiosity-cl, so only plugins from the supported subset are written (see scenes/README.md).

The GLB is read directly (it is a tiny container: a JSON chunk and a binary chunk) rather than through
trimesh, so positions/normals/UVs arrive bit-exact and unflipped. glTF and Mitsuba both put uv (0, 0) at the
top-left of an image, so UVs are written as they are.

Material mapping (pbrt-v4 -> Mitsuba), every decision is recorded per group in the generated README.md:
- diffuse (rgb or image texture)        -> twosided diffuse (bitmap texture for image maps)
- coateddiffuse, roughness r (no remap) -> twosided roughplastic, GGX, alpha = r, int_ior 1.5, nonlinear;
                                           r <= 0.001 -> twosided plastic (smooth), int_ior 1.5, nonlinear
- conductor, rgb eta/k, roughness r     -> twosided roughconductor (GGX, alpha = r) or conductor when r = 0;
                                           named spectra (metal-Ag-*) -> the RGB values Mitsuba 3 uses
                                           for them
- dielectric (eta)                      -> dielectric, int_ior = eta (default 1.5)
- displacement / bump maps              -> dropped (not supported)
- area light L                          -> area emitter radiance L on a black diffuse surface
- rgb reflectance >= 1                  -> clamped to 0.99 (radiosity-cl rejects reflectance >= 1)
Zero-area (sliver) triangles are dropped here so that both renderers see the same triangles.
pbrt materials are two-sided, Mitsuba's are not: every opaque BSDF is wrapped in twosided. pbrt orients a
triangle's geometric normal towards its shading normal; Mitsuba uses the winding. Triangles whose winding
disagrees with their vertex normals are re-wound so that both renderers see the same orientation (this
matters for the one-sided area lights).
"""

from __future__ import annotations

import json
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from xml_blocks import scene_open_lines, sensor_lines

# RGB eta/k that Mitsuba 3.9 (scalar_rgb) derives for its tabulated silver (conductor material="Ag").
NAMED_SPECTRA = {
    "metal-Ag-eta": (0.155276, 0.116728, 0.138388),
    "metal-Ag-k": (4.82835, 3.12222, 2.1469),
}
SMOOTH_COAT_ROUGHNESS = 0.001  # coateddiffuse at or below this roughness becomes smooth plastic
MAX_REFLECTANCE = 0.99  # radiosity-cl rejects reflectance >= 1 (it would create energy): clamp to this
DEGENERATE_REL = 1e-6  # drop triangles with |cross| <= this * longest edge^2 (the loader drops at 1e-7)

_COMPONENTS = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


# {{{ GLB reading


def read_glb(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """node name -> {'positions', 'normals' (or None), 'uvs' (or None), 'faces'} (world space)."""
    data = path.read_bytes()
    magic, version, _ = struct.unpack_from("<III", data, 0)
    if magic != 0x46546C67 or version != 2:
        raise ValueError(f"{path}: not a glTF 2.0 binary file")
    offset, doc, binary = 12, None, b""
    while offset < len(data):
        length, kind = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8 : offset + 8 + length]
        if kind == 0x4E4F534A:
            doc = json.loads(chunk)
        elif kind == 0x004E4942:
            binary = chunk
        offset += 8 + length

    def accessor(i: int) -> np.ndarray:
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]]).newbyteorder("<")
        width = _WIDTH[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride", 0)
        count = acc["count"]
        if stride and stride != dtype.itemsize * width:
            raise ValueError(f"{path}: strided accessors are not handled")
        arr = np.frombuffer(binary, dtype, count * width, start).reshape(count, width)
        return arr if width > 1 else arr[:, 0]

    out = {}
    for node in doc["nodes"]:
        if "mesh" not in node:
            continue
        if any(k in node for k in ("matrix", "translation", "rotation", "scale")):
            raise ValueError(f"{path}: node {node.get('name')} has a transform; expected world-space nodes")
        mesh = doc["meshes"][node["mesh"]]
        parts = []
        for prim in mesh["primitives"]:
            if prim.get("mode", 4) != 4:
                raise ValueError(f"{path}: node {node.get('name')}: only triangle primitives are handled")
            attrs = prim["attributes"]
            parts.append(
                {
                    "positions": accessor(attrs["POSITION"]).astype(np.float32),
                    "normals": accessor(attrs["NORMAL"]).astype(np.float32) if "NORMAL" in attrs else None,
                    "uvs": accessor(attrs["TEXCOORD_0"]).astype(np.float32)
                    if "TEXCOORD_0" in attrs
                    else None,
                    "faces": accessor(prim["indices"]).astype(np.int64).reshape(-1, 3),
                }
            )
        if len(parts) != 1:
            raise ValueError(f"{path}: node {node.get('name')}: expected one primitive, got {len(parts)}")
        out[node["name"]] = parts[0]
    return out


# }}}


# {{{ PLY writing


def write_ply(path: Path, positions, faces, normals=None, uvs=None, comment: str = "") -> None:
    """Binary little-endian PLY: float x y z [nx ny nz] [u v]; faces as uchar count + int indices."""
    n = len(positions)
    cols = [positions]
    props = ["x", "y", "z"]
    if normals is not None:
        cols.append(normals)
        props += ["nx", "ny", "nz"]
    if uvs is not None:
        cols.append(uvs)
        props += ["u", "v"]
    vert = np.ascontiguousarray(np.concatenate(cols, axis=1), dtype="<f4")
    face = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = faces
    header = ["ply", "format binary_little_endian 1.0"]
    if comment:
        header.append(f"comment {comment}")
    header.append(f"element vertex {n}")
    header += [f"property float {p}" for p in props]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(vert.tobytes())
        f.write(face.tobytes())


# }}}


# {{{ material mapping


@dataclass
class Mapped:
    xml: list[str]  # lines of the <bsdf> element
    summary: str  # what the source material was
    mitsuba: str  # what it became
    notes: list[str] = field(default_factory=list)
    textures: list[str] = field(default_factory=list)


def _rgb(v) -> str:
    return ", ".join(f"{float(x):.6g}" for x in v)


def _spectrum(value, what: str):
    if isinstance(value, str):
        if value not in NAMED_SPECTRA:
            raise ValueError(f"named spectrum {value!r} ({what}) has no RGB value in NAMED_SPECTRA")
        return NAMED_SPECTRA[value]
    if isinstance(value, (int, float)):
        return (value, value, value)
    return value


def _texture_or_rgb(name: str, value, textures: list[str], indent: str, notes: list[str]) -> list[str]:
    if isinstance(value, dict) and "texture" in value:
        tex = value["texture"]
        if not tex.get("file"):
            raise ValueError("missing texture must be handled by an override")
        textures.append(tex["file"])
        return [
            f'{indent}<texture type="bitmap" name="{name}">',
            f'{indent}    <string name="filename" value="{tex["file"]}"/>',
            f"{indent}</texture>",
        ]
    rgb = np.asarray(_spectrum(value, name), float)
    if np.any(rgb >= 1.0):
        notes.append(f"{name} ({_rgb(rgb)}) clamped to {MAX_REFLECTANCE:g} (reflectance must be < 1)")
        rgb = np.minimum(rgb, MAX_REFLECTANCE)
    return [f'{indent}<rgb name="{name}" value="{_rgb(rgb)}"/>']


def _describe_value(value) -> str:
    if isinstance(value, dict) and "texture" in value:
        t = value["texture"]
        return f"texture {t.get('file') or t.get('original')}" + (" (MISSING)" if t.get("missing") else "")
    if isinstance(value, str):
        return value
    return "(" + _rgb(_spectrum(value, "")) + ")"


def map_material(bsdf_id: str, group: dict, override: dict | None = None) -> Mapped:
    """Map one materials.json group to a Mitsuba BSDF element (list of XML lines)."""
    p = dict(group["pbrt_params"])
    if override:
        p.update(override.get("pbrt_params", {}))
    kind = p["type"]
    notes: list[str] = list(override.get("notes", [])) if override else []
    textures: list[str] = []
    rough = p.get("roughness", None)
    if rough is None and ("uroughness" in p or "vroughness" in p):
        ur, vr = p.get("uroughness", 0.0), p.get("vroughness", 0.0)
        if ur != vr:
            notes.append(f"anisotropic roughness {ur}/{vr} averaged")
        rough = 0.5 * (ur + vr)
    if p.get("remaproughness", False) and rough:
        raise ValueError(f"{bsdf_id}: remaproughness=true is not handled")
    if "displacement" in p:
        d = p["displacement"]["texture"]
        notes.append(f"displacement/bump map {d.get('file') or d.get('original')} dropped (not supported)")
    ind = "        "
    if group.get("emission_L_rgb"):
        inner = [
            f'{ind}<bsdf type="diffuse">',
            f'{ind}    <rgb name="reflectance" value="0, 0, 0"/>',
            f"{ind}</bsdf>",
        ]
        summary, mitsuba = (
            f"area light L = ({_rgb(group['emission_L_rgb'])}) on {kind}",
            f"area emitter radiance ({_rgb(group['emission_L_rgb'])}), twosided diffuse 0",
        )
    elif kind == "diffuse":
        refl = p.get("reflectance", 0.5)
        inner = (
            [f'{ind}<bsdf type="diffuse">']
            + _texture_or_rgb("reflectance", refl, textures, ind + "    ", notes)
            + [f"{ind}</bsdf>"]
        )
        summary, mitsuba = f"diffuse reflectance {_describe_value(refl)}", "twosided diffuse"
    elif kind == "coateddiffuse":
        refl = p.get("reflectance", 0.5)
        eta = float(p.get("eta", 1.5))
        r = 0.0 if rough is None else float(rough)
        for k in ("thickness", "albedo", "g", "maxdepth", "nsamples"):
            if k in p:
                notes.append(f"coat parameter {k} = {p[k]} ignored")
        body = _texture_or_rgb("diffuse_reflectance", refl, textures, ind + "    ", notes)
        if r <= SMOOTH_COAT_ROUGHNESS:
            inner = (
                [
                    f'{ind}<bsdf type="plastic">',
                    f'{ind}    <float name="int_ior" value="{eta:g}"/>',
                    f'{ind}    <boolean name="nonlinear" value="true"/>',
                ]
                + body
                + [f"{ind}</bsdf>"]
            )
            mitsuba = f"twosided plastic (smooth), int_ior {eta:g}, nonlinear"
            notes.append(f"coat roughness {r:g} <= {SMOOTH_COAT_ROUGHNESS:g}: smooth coat")
        else:
            inner = (
                [
                    f'{ind}<bsdf type="roughplastic">',
                    f'{ind}    <string name="distribution" value="ggx"/>',
                    f'{ind}    <float name="alpha" value="{r:g}"/>',
                    f'{ind}    <float name="int_ior" value="{eta:g}"/>',
                    f'{ind}    <boolean name="nonlinear" value="true"/>',
                ]
                + body
                + [f"{ind}</bsdf>"]
            )
            mitsuba = f"twosided roughplastic GGX alpha {r:g}, int_ior {eta:g}, nonlinear"
        summary = f"coateddiffuse reflectance {_describe_value(refl)}, roughness {r:g}"
        notes.append("pbrt's layered coat (thickness/albedo) approximated by Mitsuba's plastic model")
    elif kind == "conductor":
        if "reflectance" in p:
            raise ValueError(f"{bsdf_id}: conductor with 'reflectance' is not handled")
        eta = _spectrum(p.get("eta", "metal-Cu-eta"), "eta")
        k = _spectrum(p.get("k", "metal-Cu-k"), "k")
        r = 0.0 if rough is None else float(rough)
        common = [
            f'{ind}    <rgb name="eta" value="{_rgb(eta)}"/>',
            f'{ind}    <rgb name="k" value="{_rgb(k)}"/>',
        ]
        if r > 0:
            inner = (
                [
                    f'{ind}<bsdf type="roughconductor">',
                    f'{ind}    <string name="distribution" value="ggx"/>',
                    f'{ind}    <float name="alpha" value="{r:g}"/>',
                ]
                + common
                + [f"{ind}</bsdf>"]
            )
            mitsuba = f"twosided roughconductor GGX alpha {r:g}"
        else:
            inner = [f'{ind}<bsdf type="conductor">'] + common + [f"{ind}</bsdf>"]
            mitsuba = "twosided conductor (smooth)"
        for name in ("eta", "k"):
            if isinstance(p.get(name), str):
                notes.append(
                    f"{name} {p[name]} -> RGB ({_rgb(_spectrum(p[name], name))}) as Mitsuba 3 derives it"
                )
        summary = (
            f"conductor eta {_describe_value(p.get('eta'))}, k {_describe_value(p.get('k'))}, roughness {r:g}"
        )
    elif kind == "dielectric":
        eta = float(p.get("eta", 1.5))
        lines = [
            f'    <bsdf type="dielectric" id="{bsdf_id}">',
            f'        <float name="int_ior" value="{eta:g}"/>',
            "    </bsdf>",
        ]
        if rough:
            notes.append(f"rough dielectric roughness {rough} -> smooth dielectric")
        return Mapped(lines, f"dielectric eta {eta:g}", f"dielectric int_ior {eta:g}", notes, textures)
    else:
        raise ValueError(f"{bsdf_id}: pbrt material type {kind!r} has no mapping")
    lines = [f'    <bsdf type="twosided" id="{bsdf_id}">'] + inner + ["    </bsdf>"]
    return Mapped(lines, summary, mitsuba, notes, textures)


# }}}


def orient_to_normals(
    positions: np.ndarray, faces: np.ndarray, normals: np.ndarray | None
) -> tuple[np.ndarray, int]:
    """Re-wind triangles whose geometric normal points against the sum of their vertex normals."""
    if normals is None:
        return faces, 0
    p = positions.astype(np.float64)
    g = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    s = normals[faces].astype(np.float64).sum(axis=1)
    flip = np.einsum("ij,ij->i", g, s) < 0
    faces = faces.copy()
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces, int(flip.sum())


def drop_degenerate(positions: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Remove zero-area (sliver) triangles so Mitsuba and radiosity-cl see the same triangle list."""
    p = positions.astype(np.float64)
    p0, p1, p2 = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    cross = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    l2 = np.max(np.stack([((p1 - p0) ** 2).sum(1), ((p2 - p1) ** 2).sum(1), ((p0 - p2) ** 2).sum(1)]), axis=0)
    ok = cross > DEGENERATE_REL * l2
    return faces[ok], int((~ok).sum())


def safe_id(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)


def convert(
    src: Path,
    out: Path,
    *,
    title: str,
    header_comment: str,
    attribution_md: str,
    width: int = 512,
    height: int = 512,
    spp: int = 64,
    overrides: dict | None = None,
    extra_notes_md: str = "",
) -> dict:
    """Write out/scene.xml, out/meshes/*.ply, out/textures/*, out/README.md. Returns a summary dict."""
    overrides = overrides or {}
    materials = json.loads((src / "materials.json").read_text())["groups"]
    cam = json.loads((src / "camera.json").read_text())["camera"]
    meshes = read_glb(src / "scene.glb")
    missing = set(materials) ^ set(meshes)
    if missing:
        raise ValueError(f"{src}: GLB nodes and materials.json groups differ: {sorted(missing)}")
    mesh_dir = out / "meshes"
    if mesh_dir.exists():
        shutil.rmtree(mesh_dir)
    mesh_dir.mkdir(parents=True)

    bsdf_lines, shape_lines, rows, used_textures = [], [], [], []
    total_tris = n_emitters = 0
    for name, group in materials.items():
        sid = safe_id(name)
        bid = f"bsdf_{sid}"
        m = map_material(bid, group, overrides.get(name))
        mesh = meshes[name]
        faces, dropped = drop_degenerate(mesh["positions"], mesh["faces"])
        if dropped:
            m.notes.append(f"{dropped} zero-area triangles dropped")
        faces, flipped = orient_to_normals(mesh["positions"], faces, mesh["normals"])
        if flipped:
            m.notes.append(f"{flipped} of {len(faces)} triangles re-wound to agree with their vertex normals")
        used = np.unique(faces)  # drop vertices no triangle uses (readers such as trimesh drop them too)
        remap = np.full(len(mesh["positions"]), -1, np.int64)
        remap[used] = np.arange(len(used))
        faces = remap[faces]

        def pick(a, used=used):  # called inside this iteration only
            return None if a is None else a[used]

        write_ply(
            mesh_dir / f"{sid}.ply",
            mesh["positions"][used],
            faces,
            pick(mesh["normals"]),
            pick(mesh["uvs"]),
            comment=f"{out.name}: group {name}",
        )
        used_textures += [t for t in m.textures if t not in used_textures]
        bsdf_lines += m.xml
        shape_lines += [
            f'    <shape type="ply" id="{sid}">',
            f'        <string name="filename" value="meshes/{sid}.ply"/>',
            f'        <ref id="{bid}"/>',
        ]
        if group.get("emission_L_rgb"):
            n_emitters += 1
            shape_lines += [
                '        <emitter type="area">',
                f'            <rgb name="radiance" value="{_rgb(group["emission_L_rgb"])}"/>',
                "        </emitter>",
            ]
        shape_lines.append("    </shape>")
        total_tris += len(faces)
        rows.append((name, len(faces), m.summary, m.mitsuba, "; ".join(m.notes)))

    tex_dir = out / "textures"
    if tex_dir.exists():
        shutil.rmtree(tex_dir)
    if used_textures:
        tex_dir.mkdir()
    for t in used_textures:
        shutil.copyfile(src / t, out / t)

    origin, target, up = cam["origin"], cam["target"], cam["up"]
    xml = (
        [
            '<?xml version="1.0" encoding="utf-8"?>',
            f"<!-- {header_comment}",
            "     Generated by scenes/tools/convert_glb.py; "
            "see README.md for attribution and the material mapping. -->",
            *scene_open_lines(width, height, spp),
            *sensor_lines(f"{cam['fov_deg']:g}", "smaller", _rgb(origin), _rgb(target), _rgb(up)),
            "",
        ]
        + bsdf_lines
        + [""]
        + shape_lines
        + ["</scene>"]
    )
    (out / "scene.xml").write_text("\n".join(xml) + "\n")

    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    md = [
        f"# {title}",
        "",
        attribution_md.strip(),
        "",
        "## Files",
        "",
        "`scene.xml`, `meshes/*.ply` (binary little-endian; positions, vertex normals, UVs where the source "
        "has them) and `textures/` are generated by `convert.py` (which calls `scenes/tools/convert_glb.py`) "
        "from the shared GLB + `materials.json` + `camera.json`; do not hand-edit them, re-run the "
        "converter.",
        "",
        f"{total_tris} triangles in {len(rows)} shapes (one per material group), "
        f"{n_emitters} area emitter(s). Camera: `perspective`, fov {cam['fov_deg']:g}° on the smaller axis, "
        "look-at from camera.json; "
        f"default film {width}×{height}, {spp} spp (`$width`, `$height`, `$spp`, `$max_depth`), box filter, "
        "`path` integrator, max_depth -1.",
        "",
        "## Material mapping (every group)",
        "",
        "Source parameters are pbrt-v4's, from `materials.json`. Every opaque BSDF is wrapped in `twosided` "
        "(pbrt materials are two-sided).",
        "",
        "| group | triangles | source (pbrt-v4) | Mitsuba BSDF | notes |",
        "|---|---|---|---|---|",
    ]
    md += [f"| {n} | {t} | {s} | {mb} | {nt} |" for n, t, s, mb, nt in rows]
    if extra_notes_md:
        md += ["", extra_notes_md.strip()]
    (out / "README.md").write_text("\n".join(md) + "\n")
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    return {
        "triangles": total_tris,
        "shapes": len(rows),
        "emitters": n_emitters,
        "bytes": size,
        "textures": used_textures,
    }
