"""Mesh sources: tessellated primitives and OBJ/PLY files, validated, in local (object) space.

Why: every shape becomes a triangle mesh before the scene is assembled; this module owns the
geometry that comes out of each plugin and the file formats' failure modes (numerics.md,
"trimesh behaviour on bad inputs"): trimesh misreads relative OBJ indices, accepts ``f 0 1 2``,
returns a PointCloud for points without faces, reads a truncated PLY silently short and raises
a bare IndexError for out-of-range indices, and its import alone costs ~1.5 s. So OBJ and PLY
are parsed here with numpy (small, exact, with line numbers); PLY behind a header check that
bounds every count by the file size before anything is allocated, giving the arrays trimesh
(``process=False``) gives on the files it reads right (tests/host/test_ply_reader.py).

Primitive conventions follow Mitsuba 3 (checked against it in tests/host/test_scene_mitsuba.py):
rectangle [-1,1]^2 at z=0 facing +z, cube [-1,1]^3 (Mitsuba's 24-vertex layout), sphere of
radius 1 at the origin, disk of radius 1 at z=0 facing +z, with Mitsuba's uv parameterisations.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from ..errors import SceneError

#: Tessellation of the analytic shapes (not Mitsuba parameters, so not in the file).
SPHERE_SEGMENTS = 64  # around the z axis
SPHERE_RINGS = 32  # pole to pole
DISK_SEGMENTS = 64
#: Hard bounds on counts read from files (int32 indices on the device).
MAX_ELEMENTS = 2**31 - 1
MAX_PLY_HEADER = 1 << 16


@dataclasses.dataclass
class LocalMesh:
    vertices: np.ndarray  # float64 (N, 3), object space
    triangles: np.ndarray  # int64 (T, 3), counter-clockwise around the outward normal
    normals: np.ndarray | None = None  # float64 (N, 3) shading normals, or None (flat)
    uvs: np.ndarray | None = None  # float64 (N, 2), Mitsuba's convention (v = 0 at the image's first row)
    quads: np.ndarray | None = None  # int64 (Q, 4), counter-clockwise, triangles 2q, 2q+1 = (a,b,c), (a,c,d)
    smooth: bool = False  # normals are interpolated (sphere, meshes) rather than per face


# {{{ primitives


def rectangle() -> LocalMesh:
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float64)
    quads = np.array([[0, 1, 2, 3]], np.int64)
    return LocalMesh(
        v, quads_to_triangles(quads), np.tile([0.0, 0.0, 1.0], (4, 1)), (v[:, :2] + 1) / 2, quads
    )


_CUBE_V = np.array(
    [
        [1, -1, -1],
        [1, -1, 1],
        [-1, -1, 1],
        [-1, -1, -1],
        [1, 1, -1],
        [-1, 1, -1],
        [-1, 1, 1],
        [1, 1, 1],
        [1, -1, -1],
        [1, 1, -1],
        [1, 1, 1],
        [1, -1, 1],
        [1, -1, 1],
        [1, 1, 1],
        [-1, 1, 1],
        [-1, -1, 1],
        [-1, -1, 1],
        [-1, 1, 1],
        [-1, 1, -1],
        [-1, -1, -1],
        [1, 1, -1],
        [1, -1, -1],
        [-1, -1, -1],
        [-1, 1, -1],
    ],
    np.float64,
)


def cube() -> LocalMesh:
    """Mitsuba 3's cube: 6 faces x 4 vertices, faces (4f, 4f+1, 4f+2, 4f+3) wound outwards."""
    quads = np.arange(24, dtype=np.int64).reshape(6, 4)
    tri = quads_to_triangles(quads)
    v = _CUBE_V.copy()
    n = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    normals = np.repeat(n[::2] / np.linalg.norm(n[::2], axis=1, keepdims=True), 4, axis=0)
    uvs = np.tile([[0, 1], [1, 1], [1, 0], [0, 0]], (6, 1)).astype(np.float64)
    return LocalMesh(v, tri, normals, uvs, quads)


def sphere(segments: int = SPHERE_SEGMENTS, rings: int = SPHERE_RINGS) -> LocalMesh:
    """Unit UV sphere, poles on +-z; uv = (phi / 2pi, theta / pi) as Mitsuba's sphere."""
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, segments + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")  # (rings+1, segments+1)
    v = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 3)
    v[np.abs(v) < 1e-15] = 0.0
    uvs = np.stack([ph / (2 * np.pi), th / np.pi], -1).reshape(-1, 2)
    idx = np.arange((rings + 1) * (segments + 1)).reshape(rings + 1, segments + 1)
    a, b = idx[:-1, :-1], idx[1:, :-1]  # (i, j), (i+1, j)
    c, d = idx[1:, 1:], idx[:-1, 1:]  # (i+1, j+1), (i, j+1)
    t1 = np.stack([a, b, c], -1)[:-1].reshape(-1, 3)  # (b, c) collapse at the south pole row
    t2 = np.stack([a, c, d], -1)[1:].reshape(-1, 3)  # (a, d) collapse at the north pole row
    tri = np.concatenate([t1, t2]).astype(np.int64)
    return LocalMesh(v, tri, v.copy(), uvs, None, smooth=True)


def disk(segments: int = DISK_SEGMENTS) -> LocalMesh:
    """Unit disk at z=0 facing +z, as a fan; uv = (r, phi / 2pi) as Mitsuba's disk."""
    phi = np.linspace(0, 2 * np.pi, segments + 1)
    ring = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)
    ring[np.abs(ring) < 1e-15] = 0.0
    v = np.concatenate([[[0.0, 0.0, 0.0]], ring])
    uvs = np.concatenate([[[0.0, 0.0]], np.stack([np.ones_like(phi), phi / (2 * np.pi)], -1)])
    k = np.arange(segments)
    tri = np.stack([np.zeros_like(k), k + 1, k + 2], -1).astype(np.int64)
    return LocalMesh(v, tri, np.tile([0.0, 0.0, 1.0], (len(v), 1)), uvs, None)


def quads_to_triangles(quads: np.ndarray) -> np.ndarray:
    q = np.asarray(quads, np.int64)
    return np.stack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], 1).reshape(-1, 3)


# }}}

# {{{ normals


def vertex_normals(v: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Angle-weighted vertex normals (Thuermer & Wuethrich; what Mitsuba's meshes compute when a
    file has none)."""
    n = np.zeros_like(v)
    p = [v[tri[:, i]] for i in range(3)]
    fn = np.cross(p[1] - p[0], p[2] - p[0])
    fl = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = np.divide(fn, fl, out=np.zeros_like(fn), where=fl > 0)
    for i in range(3):
        e1 = p[(i + 1) % 3] - p[i]
        e2 = p[(i + 2) % 3] - p[i]
        l1 = np.linalg.norm(e1, axis=1)
        l2 = np.linalg.norm(e2, axis=1)
        ok = (l1 > 0) & (l2 > 0)
        cosang = np.zeros(len(tri))
        cosang[ok] = np.einsum("ij,ij->i", e1[ok], e2[ok]) / (l1[ok] * l2[ok])
        ang = np.arccos(np.clip(cosang, -1, 1)) * ok
        np.add.at(n, tri[:, i], fn * ang[:, None])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)


# }}}

# {{{ OBJ


def load_obj(path: Path, flip_tex_coords: bool = True) -> LocalMesh:
    """Wavefront OBJ: v / vt / vn / f (absolute and relative indices, polygons as fans).

    Vertices are unique per (v, vt, vn) index triple (numbered in order of first use), as in
    Mitsuba's loader; o/g/s/usemtl/mtllib and other statements are ignored (Mitsuba ignores
    materials in OBJ files). A vectorised reader handles regular files; anything it does not
    expect (and every error, for its line number) goes through the line-by-line reader.
    """
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise SceneError(path, f"cannot read mesh file: {exc.strerror or exc}") from None
    parsed = _obj_fast(text)
    if parsed is None:
        parsed = _obj_slow(path, text)
    P, T, N, corners, sizes = parsed
    with np.errstate(over="ignore", invalid="ignore"):
        finite = np.isfinite(P.astype(np.float32)).all()
    if not finite:
        check_finite_f32(path, P, parsed_lines(text))
    if len(sizes) == 0:
        what = f"{len(P)} vertices but no faces" if len(P) else "no vertices and no faces"
        raise SceneError(path, f"the mesh yields no triangles ({what})")
    nt, nn = len(T) + 1, len(N) + 1
    if (len(P) + 1) * nt * nn < 2**62:  # one int64 key per corner: a 1-D unique is much faster
        code = (corners[:, 0] * nt + (corners[:, 1] + 1)) * nn + (corners[:, 2] + 1)
        _, first, inv = np.unique(code, return_index=True, return_inverse=True)
    else:
        _, first, inv = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    K = corners[first[order]]
    ids = rank[inv.ravel()]
    starts = np.cumsum(sizes) - sizes
    ntri = sizes - 2
    f_of = np.repeat(np.arange(len(sizes)), ntri)
    k = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri)  # 0 .. size-3 within a face
    base = starts[f_of]
    tri = np.stack([ids[base], ids[base + k + 1], ids[base + k + 2]], 1).astype(np.int64)
    V = P[K[:, 0]]
    uvs = None
    if len(T) and np.any(K[:, 1] >= 0):  # corners without a vt get uv (0, 0)
        has = K[:, 1] >= 0
        uvs = np.zeros((len(K), 2))
        uvs[has] = T[K[has, 1]]
        if flip_tex_coords:
            uvs[has, 1] = 1 - uvs[has, 1]
    normals = N[K[:, 2]] if len(N) and np.all(K[:, 2] >= 0) else None
    quads = recover_quads(V, tri) if np.all(sizes == 4) else None
    return LocalMesh(V, tri, normals, uvs, quads, smooth=True)


def parsed_lines(text):
    """Line numbers of the 'v' statements (for error messages)."""
    return [i for i, line in enumerate(text.splitlines(), 1) if line.strip().startswith("v ")]


_PATTERNS = {0: (1, False), 1: (2, False), 2: (3, None)}  # slashes per token -> (components, has '//')


_STATEMENT = re.compile(r"^(v|vt|vn|f)[ \t]+([^\n]*)", re.M)


def _obj_fast(text):
    """Vectorised OBJ reader for regular files, or None when the file needs the careful reader."""
    if re.search(r"^[ \t]+\S", text, re.M):
        return None  # indented statements: careful reader
    stmts = _STATEMENT.findall(text)  # [(kind, rest of line)] in file order
    v_rest = [r for k, r in stmts if k == "v"]
    vt_rest = [r for k, r in stmts if k == "vt"]
    vn_rest = [r for k, r in stmts if k == "vn"]
    f_rest = [r for k, r in stmts if k == "f"]
    if not f_rest:
        return None
    try:

        def floats(rest, n):
            if not rest:
                return np.zeros((0, n))
            parts = [r.split() for r in rest]
            if any(len(p) != n for p in parts):
                if any(len(p) < n for p in parts):
                    raise ValueError
                parts = [p[:n] for p in parts]
            return np.array(" ".join(" ".join(p) for p in parts).split(), np.float64).reshape(-1, n)

        P, T, N = floats(v_rest, 3), floats(vt_rest, 2), floats(vn_rest, 3)
        sizes = np.fromiter((len(r.split()) for r in f_rest), np.int64, len(f_rest))
        if np.any(sizes < 3):
            return None
        joined = " ".join(f_rest)
        ntok = int(sizes.sum())
        first = f_rest[0].split()[0]
        slashes = first.count("/")
        if slashes > 2 or joined.count("/") != slashes * ntok:
            return None
        double = "//" in first
        if joined.count("//") != (ntok if double else 0):
            return None
        width = 2 if double else slashes + 1
        nums = np.array(joined.replace("//", " ").replace("/", " ").split(), np.int64)
        if len(nums) != ntok * width:
            return None
        nums = nums.reshape(ntok, width)
    except (ValueError, OverflowError):
        return None
    if np.any(nums == 0):
        return None
    cols = [0, 2] if double else list(range(width))
    corners = np.full((ntok, 3), -1, np.int64)
    relative = bool(np.any(nums < 0))
    if relative:  # counts of v / vt / vn defined before each face
        code = {"v": 0, "vt": 1, "vn": 2, "f": 3}
        kinds = np.array([code[k] for k, _ in stmts], np.int8)
        is_face = kinds == 3
        before = [np.repeat(np.cumsum(kinds == k)[is_face], sizes) for k in range(3)]
    totals = (len(P), len(T), len(N))
    for c, col in enumerate(cols):
        idx = nums[:, c]
        idx = np.where(idx < 0, before[col] + idx, idx - 1) if relative else idx - 1
        if np.any(idx < 0) or np.any(idx >= totals[col]):
            return None
        corners[:, col] = idx
    return P, T, N, corners, sizes


def _obj_slow(path, text):
    pos, tex, nor = [], [], []
    pos_lines = []
    faces = []  # per polygon: list of (vi, ti, ni) 0-based (-1 absent)
    face_lines = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line[0] == "#":
            continue
        head, _, rest = line.replace("\t", " ").partition(" ")
        if head == "v":
            parts = rest.split()
            if len(parts) < 3:
                raise SceneError(path, f"vertex with {len(parts)} coordinates (need 3)", line=lineno)
            pos.append(parts[:3])
            pos_lines.append(lineno)
        elif head == "vt":
            parts = rest.split()
            if len(parts) < 2:
                parts = (parts + ["0", "0"])[:2]
            tex.append(parts[:2])
        elif head == "vn":
            parts = rest.split()
            if len(parts) < 3:
                raise SceneError(path, f"normal with {len(parts)} components (need 3)", line=lineno)
            nor.append(parts[:3])
        elif head == "f":
            toks = rest.split()
            if len(toks) < 3:
                raise SceneError(path, f"face with {len(toks)} vertices (need at least 3)", line=lineno)
            corner = []
            for tok in toks:
                fields = tok.split("/")
                if len(fields) > 3:
                    raise SceneError(path, f"bad face vertex {tok!r}", line=lineno)
                ids = []
                for k, (f, count) in enumerate(zip(fields + ["", ""], (len(pos), len(tex), len(nor)))):
                    if k >= 3:
                        break
                    if f == "":
                        if k == 0:
                            raise SceneError(
                                path, f"bad face vertex {tok!r}: missing position index", line=lineno
                            )
                        ids.append(-1)
                        continue
                    try:
                        i = int(f)
                    except ValueError:
                        raise SceneError(path, f"bad face index {f!r} in {tok!r}", line=lineno) from None
                    if i == 0:
                        raise SceneError(
                            path, f"face index 0 in {tok!r}: OBJ indices start at 1", line=lineno
                        )
                    if i < 0:  # relative: -1 is the last one defined so far
                        i = count + i
                        if i < 0:
                            raise SceneError(
                                path,
                                f"relative face index {f} in {tok!r} points before the first "
                                f"element ({count} defined so far)",
                                line=lineno,
                            )
                    else:
                        i -= 1
                    ids.append(i)
                corner.append(tuple(ids))
            faces.append(corner)
            face_lines.append(lineno)
    try:
        P = np.array(pos, dtype=np.float64).reshape(-1, 3)
        T = np.array(tex, dtype=np.float64).reshape(-1, 2)
        N = np.array(nor, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        for lineno, parts in zip(pos_lines, pos):
            try:
                [float(x) for x in parts]
            except ValueError:
                raise SceneError(path, f"could not parse vertex {' '.join(parts)!r}", line=lineno) from None
        raise SceneError(path, "could not parse a texture coordinate or normal") from None
    check_finite_f32(path, P, pos_lines)
    for corner, lineno in zip(faces, face_lines):
        for vi, ti, ni in corner:
            if vi >= len(P):
                raise SceneError(
                    path, f"face refers to vertex {vi + 1} but the file has {len(P)} vertices", line=lineno
                )
            if ti >= len(T):
                raise SceneError(
                    path, f"face refers to texture coordinate {ti + 1} but the file has {len(T)}", line=lineno
                )
            if ni >= len(N):
                raise SceneError(
                    path, f"face refers to normal {ni + 1} but the file has {len(N)}", line=lineno
                )
    corners = np.array([c for f in faces for c in f], np.int64).reshape(-1, 3)
    sizes = np.array([len(f) for f in faces], np.int64)
    return P, T, N, corners, sizes


def recover_quads(v: np.ndarray, tri: np.ndarray) -> np.ndarray | None:
    """Quads (Q, 4) when EVERY consecutive triangle pair (2q, 2q+1) is a fan (a, b, c), (a, c, d) of a
    planar, strictly convex quad; else None. Used for OBJ files whose faces are all quads (a quad
    written as two triangles stays two triangles)."""
    if len(tri) == 0 or len(tri) % 2:
        return None
    t0, t1 = tri[0::2], tri[1::2]
    if not (np.array_equal(t0[:, 0], t1[:, 0]) and np.array_equal(t0[:, 2], t1[:, 1])):
        return None
    q = np.stack([t0[:, 0], t0[:, 1], t0[:, 2], t1[:, 2]], 1)
    if np.any([len(set(r)) < 4 for r in q.tolist()]):
        return None
    return q if planar_convex_quads(v, q) else None


def planar_convex_quads(v: np.ndarray, q: np.ndarray, tol: float = 1e-6) -> bool:
    """True when every quad (a, b, c, d) is planar (within *tol* of its size) and strictly convex."""
    p = v[q]  # (Q, 4, 3)
    n = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])  # diagonal cross: the quad's normal
    ln = np.linalg.norm(n, axis=1)
    if np.any(ln == 0):
        return False
    n = n / ln[:, None]
    size = np.sqrt(ln)
    off = np.abs(np.einsum("qkj,qj->qk", p - p[:, :1], n)).max(axis=1)
    if np.any(off > tol * size):
        return False
    for k in range(4):  # every corner turns the same way
        e1 = p[:, (k + 1) % 4] - p[:, k]
        e2 = p[:, (k + 2) % 4] - p[:, (k + 1) % 4]
        if np.any(np.einsum("qj,qj->q", np.cross(e1, e2), n) <= 0):
            return False
    return True


# }}}

# {{{ PLY

_PLY_SIZES = {
    "char": 1,
    "uchar": 1,
    "int8": 1,
    "uint8": 1,
    "short": 2,
    "ushort": 2,
    "int16": 2,
    "uint16": 2,
    "int": 4,
    "uint": 4,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}


def ply_header(path: Path, data_size: int, head: bytes):
    """Parse and bound a PLY header. Returns (format, {element: (count, [props])}, header_bytes)."""
    fmt, elements, header_len = _ply_header(path, data_size, head)
    return fmt, {n: (c, [p[1] for p in props]) for n, (c, props) in elements.items()}, header_len


def _ply_header(path: Path, data_size: int, head: bytes):
    """:func:`ply_header` with each property as (kind, name, size, item size, [type names]), the
    elements in file order."""
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise SceneError(path, "not a PLY file (no 'ply' magic or no 'end_header' in the first 64 KiB)")
    nl = head.find(b"\n", end)
    if nl < 0:
        raise SceneError(path, "truncated PLY header")
    header_len = nl + 1
    fmt = None
    elements: dict[str, list] = {}
    order = []
    current = None
    for lineno, raw in enumerate(head[:end].decode("ascii", "replace").splitlines(), 1):
        parts = raw.split()
        if not parts or parts[0] in ("ply", "comment", "obj_info"):
            continue
        if parts[0] == "format":
            if len(parts) < 2 or parts[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise SceneError(path, f"unknown PLY format {raw!r}", line=lineno)
            fmt = parts[1]
        elif parts[0] == "element":
            if len(parts) != 3 or not re.fullmatch(r"\d+", parts[2]):
                raise SceneError(path, f"bad element line {raw!r}", line=lineno)
            count = int(parts[2])
            if count > MAX_ELEMENTS:
                raise SceneError(
                    path,
                    f"PLY header claims {count} {parts[1]} elements (more than {MAX_ELEMENTS})",
                    line=lineno,
                )
            current = [count, []]
            elements[parts[1]] = current
            order.append(parts[1])
        elif parts[0] == "property":
            if current is None:
                raise SceneError(path, "property before any element", line=lineno)
            if len(parts) >= 5 and parts[1] == "list":
                if parts[2] not in _PLY_SIZES or parts[3] not in _PLY_SIZES:
                    raise SceneError(path, f"unknown PLY type in {raw!r}", line=lineno)
                current[1].append(("list", parts[4], _PLY_SIZES[parts[2]], _PLY_SIZES[parts[3]], parts[2:4]))
            elif len(parts) == 3 and parts[1] in _PLY_SIZES:
                current[1].append(("scalar", parts[2], _PLY_SIZES[parts[1]], 0, parts[1:2]))
            else:
                raise SceneError(path, f"bad property line {raw!r}", line=lineno)
        else:
            raise SceneError(path, f"unknown PLY header line {raw!r}", line=lineno)
    if fmt is None:
        raise SceneError(path, "PLY header has no format line")
    body = data_size - header_len
    need = 0
    for name in order:
        count, props = elements[name]
        if fmt == "ascii":
            per = 2 * max(1, len(props))  # at least "0 " per value
            if name == "face":
                per = 8  # "3 0 1 2\n"
        else:
            per = 0
            for kind, _, a, b, _ in props:
                per += a if kind == "scalar" else a + (3 * b if name == "face" else 0)
        need += count * per
    if need > body:
        claims = ", ".join(f"{elements[n][0]} {n}" for n in order)
        raise SceneError(
            path,
            f"truncated PLY: the header claims {claims}, which needs at least {need} bytes, "
            f"but the file has {body} bytes after the header",
        )
    return fmt, {n: (elements[n][0], elements[n][1]) for n in order}, header_len


def check_ascii_ply_faces(path: Path, elements: dict, header_len: int):
    """trimesh's ASCII reader takes a face line's first indices and ignores its list count
    ('200 0 1 2' loads as a triangle): require each face line to hold exactly count indices.
    Only for faces whose single property is the index list (what the subset documents)."""
    if len(elements.get("face", (0, []))[1]) != 1:
        return
    with open(path, "rb") as fh:
        header_lines = fh.read(header_len).count(b"\n")
        lines = fh.read().decode("ascii", "replace").splitlines()
    first = 0  # line of the first face: elements precede each other in header order
    for name, (count, _) in elements.items():
        if name == "face":
            break
        first += count
    for i, raw in enumerate(lines[first : first + elements["face"][0]]):
        tok = raw.split()
        where = header_lines + first + i + 1
        if not tok or not tok[0].isdigit():
            raise SceneError(path, f"face {i}: expected a list count, got {raw.strip()[:40]!r}", line=where)
        if int(tok[0]) != len(tok) - 1:
            raise SceneError(
                path,
                f"face {i}: the list count says {tok[0]} indices but the line holds {len(tok) - 1}",
                line=where,
            )


#: PLY scalar types as numpy type codes (byte order added per file)
_PLY_NUMPY = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}

#: per-vertex texture coordinate names, in the order they are looked for (trimesh's order)
_PLY_UV_NAMES = (("texture_u", "texture_v"), ("u", "v"), ("s", "t"))

#: names of the face element's index list (any other name works when it is the only property)
_PLY_INDEX_NAMES = ("vertex_index", "vertex_indices")


def _ply_binary(path, fmt, elements, data: memoryview):
    """The elements of a binary PLY body: per element {property: values}; a scalar property's
    values are an array (count,), a list property's a pair (list lengths (count,) int64, all
    items flat)."""
    bo = "<" if fmt == "binary_little_endian" else ">"
    out, off = {}, 0
    for name, (count, props) in elements.items():
        if all(p[0] == "scalar" for p in props):
            dt = np.dtype([(f"p{k}", bo + _PLY_NUMPY[p[4][0]]) for k, p in enumerate(props)])
            if off + count * dt.itemsize > len(data):
                raise SceneError(path, f"truncated PLY: the data ends inside the {name!r} element")
            rec = np.frombuffer(data, dt, count, off)
            off += count * dt.itemsize
            out[name] = {p[1]: rec[f"p{k}"] for k, p in enumerate(props)}
            continue
        got, off = _ply_binary_lists(path, name, count, props, bo, data, off)
        out[name] = got
    return out


def _ply_binary_lists(path, name, count, props, bo, data, off):
    """An element with list properties, at byte *off*: (values as :func:`_ply_binary` gives,
    the offset after it). Lists of one length throughout (all triangles, all quads) are read as
    fixed records; others row by row."""
    cols = {}
    if count == 0:
        for p in props:
            cols[p[1]] = np.zeros(0) if p[0] == "scalar" else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        return cols, off
    # the list lengths of the first row, then one record type for all rows with them
    fields, pos = [], off
    for k, p in enumerate(props):
        if p[0] == "scalar":
            fields.append((f"p{k}", bo + _PLY_NUMPY[p[4][0]]))
            pos += p[2]
            continue
        cdt = np.dtype(bo + _PLY_NUMPY[p[4][0]])
        if pos + cdt.itemsize > len(data):
            raise SceneError(path, f"truncated PLY: the data ends inside the {name!r} element")
        n = int(np.frombuffer(data, cdt, 1, pos)[0])
        if n < 0:
            raise SceneError(path, f"{name} 0: negative list length {n}")
        fields.append((f"c{k}", cdt))
        fields.append((f"p{k}", bo + _PLY_NUMPY[p[4][1]], (n,)))
        pos += cdt.itemsize + n * p[3]
    dt = np.dtype(fields)
    if off + count * dt.itemsize <= len(data):
        rec = np.frombuffer(data, dt, count, off)
        uniform = all(
            bool((rec[f"c{k}"] == dt[f"p{k}"].shape[0]).all()) for k, p in enumerate(props) if p[0] == "list"
        )
        if uniform:
            for k, p in enumerate(props):
                v = rec[f"p{k}"]
                if p[0] == "scalar":
                    cols[p[1]] = v
                else:
                    n = dt[f"p{k}"].shape[0]
                    cols[p[1]] = (np.full(count, n, np.int64), v.reshape(-1))
            return cols, off + count * dt.itemsize
    # lists of different lengths (triangles and quads mixed): row by row
    import struct  # noqa: PLC0415

    vals = {p[1]: [] for p in props}
    lens = {p[1]: [] for p in props if p[0] == "list"}
    for row in range(count):
        for p in props:
            code = np.dtype(_PLY_NUMPY[p[4][0]]).char
            try:
                (v,) = struct.unpack_from(bo + code, data, off)
                off += p[2]
                if p[0] == "scalar":
                    vals[p[1]].append(v)
                    continue
                if v < 0:
                    raise SceneError(path, f"{name} {row}: negative list length {v}")
                icode = np.dtype(_PLY_NUMPY[p[4][1]]).char
                vals[p[1]].extend(struct.unpack_from(f"{bo}{v}{icode}", data, off))
                lens[p[1]].append(v)
                off += v * p[3]
            except struct.error:
                raise SceneError(path, f"truncated PLY: the data ends inside {name} {row}") from None
    for p in props:
        t = np.dtype(_PLY_NUMPY[p[4][0 if p[0] == "scalar" else 1]])
        v = np.array(vals[p[1]], t)
        cols[p[1]] = v if p[0] == "scalar" else (np.array(lens[p[1]], np.int64), v)
    return cols, off


def _ply_ascii(path, elements, header_lines: int, text: str):
    """The elements of an ASCII PLY body (as :func:`_ply_binary` gives them): one line per
    element, values parsed as float64 and cast to the property's type (what trimesh does)."""
    lines = text.splitlines()
    out, row0 = {}, 0
    for name, (count, props) in elements.items():
        rows = [ln.split() for ln in lines[row0 : row0 + count]]
        if len(rows) < count:
            what = {"vertex": "vertices", "face": "faces"}.get(name, f"{name} elements")
            raise SceneError(
                path, f"truncated PLY: the header claims {count} {what} but {len(rows)} were read"
            )
        cols = {}
        if all(p[0] == "scalar" for p in props):
            bad = [i for i, r in enumerate(rows) if len(r) != len(props)]
            if bad:
                i = bad[0]
                raise SceneError(
                    path,
                    f"{name} {i}: expected {len(props)} values, the line holds {len(rows[i])}",
                    line=header_lines + row0 + i + 1,
                )
            flat = _ascii_numbers(path, [t for r in rows for t in r], header_lines + row0 + 1)
            table = flat.reshape(count, len(props))
            for k, p in enumerate(props):
                cols[p[1]] = table[:, k].astype(_PLY_NUMPY[p[4][0]])
        else:
            cols = _ply_ascii_lists(path, name, rows, props, header_lines + row0 + 1)
        out[name] = cols
        row0 += count
    return out


def _ascii_numbers(path, tokens, line):
    try:
        return np.array(tokens, np.float64)
    except ValueError as exc:
        raise SceneError(path, f"not a number in the PLY body ({exc})", line=line) from None


def _ply_ascii_lists(path, name, rows, props, first_line):
    vals = {p[1]: [] for p in props}
    lens = {p[1]: [] for p in props if p[0] == "list"}
    for i, r in enumerate(rows):
        pos = 0
        for p in props:
            if p[0] == "scalar":
                vals[p[1]].append(r[pos] if pos < len(r) else "x")
                pos += 1
                continue
            n = r[pos] if pos < len(r) else ""
            if not n.isdigit():
                raise SceneError(
                    path, f"{name} {i}: expected a list length, got {n[:40]!r}", line=first_line + i
                )
            n = int(n)
            if pos + 1 + n > len(r):
                raise SceneError(
                    path,
                    f"{name} {i}: the list length says {n} values but the line holds {len(r) - pos - 1}",
                    line=first_line + i,
                )
            vals[p[1]].extend(r[pos + 1 : pos + 1 + n])
            lens[p[1]].append(n)
            pos += 1 + n
    cols = {}
    for p in props:
        v = _ascii_numbers(path, vals[p[1]], first_line).astype(
            _PLY_NUMPY[p[4][0 if p[0] == "scalar" else 1]]
        )
        cols[p[1]] = v if p[0] == "scalar" else (np.array(lens[p[1]], np.int64), v)
    return cols


def _ply_triangles(path, lens, flat):
    """Triangles of faces given as list lengths and their indices, flat: triangles as they are,
    quads split (0, 1, 2), (2, 3, 0), larger polygons fanned from their first corner; in
    trimesh's order (the triangles, the quads' first halves, their second halves, the fans)."""
    lens = np.asarray(lens, np.int64)
    flat = np.asarray(flat, np.int64)
    short = np.flatnonzero(lens < 3)
    if len(short):
        i = int(short[0])
        raise SceneError(path, f"face {i} has {int(lens[i])} vertex indices (a face needs at least 3)")
    if len(lens) and (lens == lens[0]).all() and lens[0] in (3, 4):
        F = flat.reshape(len(lens), int(lens[0]))
        return F if lens[0] == 3 else np.concatenate([F[:, [0, 1, 2]], F[:, [2, 3, 0]]])
    start = np.r_[0, np.cumsum(lens)[:-1]]
    tri = start[lens == 3][:, None] + np.arange(3)
    quad = flat[start[lens == 4][:, None] + np.arange(4)]
    big = np.flatnonzero(lens > 4)
    fan_face = np.repeat(big, lens[big] - 2)  # one row per fan triangle
    k = np.arange(len(fan_face)) - np.repeat(np.r_[0, np.cumsum(lens[big] - 2)[:-1]], lens[big] - 2)
    s = start[fan_face]
    fans = np.stack([flat[s], flat[s + 1 + k], flat[s + 2 + k]], 1)
    parts = [flat[tri].reshape(-1, 3), quad[:, [0, 1, 2]], quad[:, [2, 3, 0]], fans]
    return np.concatenate([x.reshape(-1, 3) for x in parts])


def load_ply(path: Path) -> LocalMesh:
    """A PLY mesh (binary either byte order, or ASCII): vertex x y z, optional nx ny nz, optional
    texture coordinates (texture_u texture_v, u v or s t), faces as index lists of any integer
    type (see :func:`_ply_triangles`). Read with numpy; the arrays are those trimesh's loader
    (``process=False``) gives on the files it reads right (float32 values as float64, uvs 0 on
    vertices no face uses)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise SceneError(path, f"cannot read mesh file: {exc.strerror or exc}") from None
    head = raw[:MAX_PLY_HEADER]
    fmt, elements, header_len = _ply_header(path, len(raw), head)
    names = {n: (c, [p[1] for p in props]) for n, (c, props) in elements.items()}
    if fmt == "ascii":
        check_ascii_ply_faces(path, names, header_len)
    if "vertex" not in elements:
        raise SceneError(path, "PLY file has no 'vertex' element")
    nv, vprops = names["vertex"]
    nf = elements.get("face", (0, []))[0]
    if nv == 0 and nf == 0:
        raise SceneError(path, "the mesh yields no triangles (empty PLY: 0 vertices, 0 faces)")
    if nf == 0:
        raise SceneError(path, f"the mesh yields no triangles ({nv} vertices but no faces)")
    for axis in "xyz":
        if axis not in vprops:
            raise SceneError(path, f"the PLY vertex element has no {axis!r} property")
    fprops = elements["face"][1]
    lists = [p[1] for p in fprops if p[0] == "list"]
    index = (
        lists[0] if len(fprops) == 1 and lists else next((n for n in _PLY_INDEX_NAMES if n in lists), None)
    )
    if index is None:
        raise SceneError(path, "the PLY face element has no vertex_indices list")
    if fmt == "ascii":
        text = raw[header_len:].decode("ascii", "replace")
        body = _ply_ascii(path, elements, raw[:header_len].count(b"\n"), text)
    else:
        body = _ply_binary(path, fmt, elements, memoryview(raw)[header_len:])
    vx = body["vertex"]
    V = np.column_stack([vx[a] for a in "xyz"]).astype(np.float64)
    F = _ply_triangles(path, *body["face"][index])
    check_finite_f32(path, V)
    bad = (F < 0) | (F >= len(V))
    if bad.any():
        i = int(np.argmax(bad.any(axis=1)))
        raise SceneError(
            path, f"face {i} refers to vertex {int(F[i][bad[i]][0])} but the file has {len(V)} vertices"
        )
    normals = None
    if {"nx", "ny", "nz"} <= set(vprops):
        normals = np.column_stack([vx[a] for a in ("nx", "ny", "nz")]).astype(np.float64)
    uvs = None
    for u, v in _PLY_UV_NAMES:
        if u in vx and v in vx:
            used = F.reshape(-1)
            uvs = np.zeros((len(V), 2))
            uvs[used, 0] = vx[u][used]
            uvs[used, 1] = vx[v][used]
            break
    return LocalMesh(V, F, normals, uvs, None, smooth=True)


# }}}


def check_finite_f32(path, P: np.ndarray, lines=None):
    """Coordinates must be finite after the float32 cast (1e39 overflows to inf)."""
    with np.errstate(over="ignore", invalid="ignore"):
        ok = np.isfinite(P.astype(np.float32)).all(axis=1)
    if not ok.all():
        i = int(np.argmin(ok))
        line = lines[i] if lines is not None else None
        raise SceneError(
            path,
            f"vertex {i + 1} has a non-finite coordinate after the float32 cast: "
            f"{P[i].tolist()} (|x| must stay below 3.4e38)",
            line=line,
        )
