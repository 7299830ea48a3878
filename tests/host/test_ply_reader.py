"""The numpy PLY reader (scene/meshes.py ``load_ply``, issue 15).

Oracles: trimesh's loader (``process=False``, the arrays the loader took from it before it read
PLY itself), bit for bit, on every PLY under scenes/ and on written files trimesh reads right;
hand-written files whose vertices, triangles, normals and uvs are known; malformed files, which
must give one line naming the file and the reason (exit code 2 through the CLI).
"""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest

from radiosity_cl import cli
from radiosity_cl.errors import SceneError
from radiosity_cl.scene import meshes
from tests.conftest import ROOT

PLYS = sorted((ROOT / "scenes").rglob("*.ply"))


def _trimesh_arrays(path):
    """What the trimesh-based loader returned: vertices, triangles, normals (when the file has
    nx ny nz), uvs (when trimesh finds texture coordinates)."""
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.load(str(path), file_type="ply", process=False, force=None)
    V = np.asarray(m.vertices, np.float64).reshape(-1, 3)
    F = np.asarray(m.faces, np.int64).reshape(-1, 3)
    head = path.read_bytes()[: meshes.MAX_PLY_HEADER]
    vprops = meshes.ply_header(path, path.stat().st_size, head)[1]["vertex"][1]
    N = np.asarray(m.vertex_normals, np.float64).reshape(-1, 3) if {"nx", "ny", "nz"} <= set(vprops) else None
    uv = getattr(getattr(m, "visual", None), "uv", None)
    uv = np.asarray(uv, np.float64).reshape(-1, 2) if uv is not None and len(uv) == len(V) else None
    return V, F, N, uv


def _assert_bitwise(got, want):
    for name, g, w in zip(("vertices", "triangles", "normals", "uvs"), got, want):
        if w is None:
            assert g is None, name
            continue
        assert g is not None, name
        g = np.ascontiguousarray(g)
        assert g.dtype == w.dtype and g.shape == w.shape, (name, g.dtype, g.shape, w.dtype, w.shape)
        assert g.tobytes() == np.ascontiguousarray(w).tobytes(), name


def _arrays(m):
    return m.vertices, m.triangles, m.normals, m.uvs


def test_every_bundled_ply_as_trimesh_reads_it():
    assert len(PLYS) >= 40
    for p in PLYS:
        _assert_bitwise(_arrays(meshes.load_ply(p)), _trimesh_arrays(p))


# {{{ written files

# a unit square in two triangles and a pentagon; values with no exact float32 (0.1) check the
# float64 -> float32 -> float64 path of ASCII values
_V = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.1, 0.2, 0.3], [2, 0, 0], [3, 1, 0], [2, 2, 0]],
    np.float64,
)
_N = np.tile([0.0, 0.0, 1.0], (8, 1))
_UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.25], [0.1, 0.9], [0.7, 0.3], [0.2, 0.2]])


def _write(path, fmt, faces, uv_names=("u", "v"), count_t="uchar", index_t="int", vertex_extra=False):
    """A PLY of _V (+ normals, uvs under *uv_names*, a uchar 'red' property with *vertex_extra*)
    and *faces* (lists)."""
    props = ["x", "y", "z", "nx", "ny", "nz"] + ([] if uv_names is None else list(uv_names))
    head = [
        "ply",
        f"format {fmt} 1.0",
        "comment written by test_ply_reader",
        f"element vertex {len(_V)}",
    ]
    head += [f"property float {p}" for p in props]
    if vertex_extra:
        head.append("property uchar red")
    head += [f"element face {len(faces)}", f"property list {count_t} {index_t} vertex_indices", "end_header"]
    cols = [_V, _N] + ([] if uv_names is None else [_UV])
    rows = np.concatenate(cols, 1)
    if fmt == "ascii":
        lines = [" ".join(repr(float(x)) for x in r) + (" 7" if vertex_extra else "") for r in rows]
        lines += [" ".join(str(i) for i in [len(f), *f]) for f in faces]
        path.write_bytes(("\n".join(head + lines) + "\n").encode())
        return
    bo = "<" if fmt == "binary_little_endian" else ">"
    code = {"uchar": "B", "ushort": "H", "uint": "I", "int": "i", "short": "h", "char": "b"}
    body = b""
    for r in rows:
        body += struct.pack(f"{bo}{len(r)}f", *r) + (struct.pack("B", 7) if vertex_extra else b"")
    for f in faces:
        body += struct.pack(f"{bo}{code[count_t]}{len(f)}{code[index_t]}", len(f), *f)
    path.write_bytes(("\n".join(head) + "\n").encode() + body)


_TRIS = [[0, 1, 2], [0, 2, 3], [1, 5, 6]]
_QUADS = [[0, 1, 2, 3], [1, 5, 6, 2]]
# faces that use every vertex: trimesh drops unused vertices of a file with uvs (its texture fix)
_TRIS_ALL = _TRIS + [[4, 6, 7]]
_QUADS_ALL = _QUADS + [[4, 5, 6, 7]]
_MIXED = [[0, 1, 2, 3], [4, 5, 6], [1, 5, 6, 7, 2], [0, 1, 4]]  # quad, triangle, pentagon, triangle
_F32 = _V.astype(np.float32).astype(np.float64)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("count_t, index_t", [("uchar", "int"), ("uchar", "uint"), ("ushort", "ushort")])
def test_triangles_known_content(tmp_path, fmt, count_t, index_t):
    p = tmp_path / "m.ply"
    _write(p, fmt, _TRIS, count_t=count_t, index_t=index_t, vertex_extra=True)
    m = meshes.load_ply(p)
    np.testing.assert_array_equal(m.vertices, _F32)
    assert m.vertices.dtype == np.float64
    np.testing.assert_array_equal(m.triangles, _TRIS)
    np.testing.assert_array_equal(m.normals, _N)
    # uvs on the vertices the faces use, 0 on the others (3, 4, 7 are unused here)
    want = _UV.astype(np.float32).astype(np.float64)
    want[[4, 7]] = 0
    np.testing.assert_array_equal(m.uvs, want)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_quads_and_polygons_known_triangles(tmp_path, fmt):
    p = tmp_path / "q.ply"
    _write(p, fmt, _QUADS)
    # all quads: the first halves (0, 1, 2), then the second halves (2, 3, 0)
    np.testing.assert_array_equal(meshes.load_ply(p).triangles, [[0, 1, 2], [1, 5, 6], [2, 3, 0], [6, 2, 1]])
    _write(p, fmt, _MIXED)
    # the triangles, the quads' halves, then the pentagon fanned from its first corner
    want = [[4, 5, 6], [0, 1, 4], [0, 1, 2], [2, 3, 0], [1, 5, 6], [1, 6, 7], [1, 7, 2]]
    np.testing.assert_array_equal(meshes.load_ply(p).triangles, want)


@pytest.mark.parametrize("uv_names", [("u", "v"), ("s", "t"), ("texture_u", "texture_v"), None])
@pytest.mark.parametrize(
    "fmt, faces",
    [
        ("ascii", _TRIS_ALL),
        ("ascii", _QUADS_ALL),
        ("ascii", _MIXED),
        ("binary_little_endian", _QUADS_ALL),
        ("binary_big_endian", _TRIS_ALL),
    ],
)
def test_written_files_as_trimesh_reads_them(tmp_path, uv_names, fmt, faces):
    """Where trimesh reads a file right (ASCII, or binary lists of one length) the arrays agree bit
    for bit, uvs included."""
    p = tmp_path / "m.ply"
    _write(p, fmt, faces, uv_names=uv_names)
    _assert_bitwise(_arrays(meshes.load_ply(p)), _trimesh_arrays(p))


def test_mixed_binary_lists_are_read_row_by_row(tmp_path):
    """Binary faces of different lengths (trimesh assumes the first face's length for all)."""
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    _write(a, "ascii", _MIXED)
    _write(b, "binary_big_endian", _MIXED, count_t="uchar", index_t="uint")
    ma, mb = meshes.load_ply(a), meshes.load_ply(b)
    for x, y in zip(_arrays(ma), _arrays(mb)):
        np.testing.assert_array_equal(x, y)


# }}}

# {{{ malformed files


def _good_binary(tmp_path):
    p = tmp_path / "m.ply"
    _write(p, "binary_little_endian", _TRIS)
    return p


@pytest.mark.parametrize(
    "edit, reason",
    [
        (lambda b: b[:-5], "truncated PLY"),
        (
            lambda b: b.replace(b"property list uchar int vertex_indices", b"property int vertex_indices"),
            "no vertex_indices list",
        ),
        (lambda b: b.replace(b"property float x\n", b"property float w\n"), "no 'x' property"),
    ],
)
def test_malformed_binary(tmp_path, edit, reason):
    p = _good_binary(tmp_path)
    p.write_bytes(edit(p.read_bytes()))
    with pytest.raises(SceneError, match=reason) as info:
        meshes.load_ply(p)
    assert "m.ply" in str(info.value) and "\n" not in str(info.value)


def test_mixed_binary_truncated(tmp_path):
    p = tmp_path / "m.ply"
    _write(p, "binary_little_endian", _MIXED)
    p.write_bytes(p.read_bytes()[:-3])
    with pytest.raises(SceneError, match="truncated PLY"):
        meshes.load_ply(p)


@pytest.mark.parametrize(
    "bad, reason",
    [
        ("0 0 zero 0 0 1 0 0", "not a number"),
        ("0 0 0 0 0 1", "expected 8 values, the line holds 6"),
    ],
)
def test_malformed_ascii_vertex(tmp_path, bad, reason):
    p = tmp_path / "m.ply"
    _write(p, "ascii", _TRIS)
    lines = p.read_text().splitlines()
    i = lines.index("end_header") + 1
    lines[i] = bad
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(SceneError, match=reason) as info:
        meshes.load_ply(p)
    assert "m.ply" in str(info.value)


def test_face_with_two_indices(tmp_path):
    p = tmp_path / "m.ply"
    _write(p, "ascii", [[0, 1, 2], [0, 1]])
    with pytest.raises(SceneError, match="face 1 has 2 vertex indices"):
        meshes.load_ply(p)


def test_malformed_ply_through_the_cli(tmp_path, capsys):
    p = tmp_path / "m.ply"
    _write(p, "binary_little_endian", _TRIS)
    p.write_bytes(p.read_bytes()[:-7])
    scene = tmp_path / "s.xml"
    scene.write_text(
        '<scene version="3.0.0"><shape type="rectangle"><emitter type="area"><rgb name="radiance" '
        'value="1"/></emitter></shape><shape type="ply"><string name="filename" value="m.ply"/>'
        "</shape></scene>"
    )
    out = tmp_path / "o.png"
    argv = ["render", str(scene), "--method", "direct", "--width", "8", "--height", "8", "--spp", "1"]
    rc = cli.main([*argv, "--quiet", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "m.ply" in lines[0] and "truncated PLY" in lines[0], err
    assert "Traceback" not in err and not out.exists()


# }}}


def test_loading_a_ply_scene_does_not_import_trimesh():
    code = "import sys, radiosity_cl; radiosity_cl.load_file(sys.argv[1]); print('trimesh' in sys.modules)"
    r = subprocess.run(
        [sys.executable, "-c", code, str(ROOT / "scenes" / "office" / "scene.xml")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
