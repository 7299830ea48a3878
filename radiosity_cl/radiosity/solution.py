"""The radiosity solution: per-element and per-vertex values, stats, and the solution file.

Why: the first pass is expensive and view-independent, so it is saved once and reused by every
render. Emission E, radiosity B, direct irradiance H_direct = sum_j F_ij E_j and indirect
irradiance H_indirect = sum_j F_ij (B_j - E_j) are kept apart, so each render method takes what
it needs and nothing is counted twice (two-pass recomputes direct light and uses only the
indirect part). Per-vertex values (area-weighted over the adjacent elements of the same
surface; vertices are never shared across surfaces) give smooth interpolation.

Two-sided surfaces have one element per side (``geometry.elements``); the per-element arrays
cover both (back elements last). ``vertex_H_indirect_back`` / ``vertex_B_reflected_back`` are the
per-vertex values of the BACK side: averaged over ``mesh.tri_element_back`` where a triangle has a
back element and equal to the front arrays where it is one-sided, so a renderer that hits a
triangle's back face reads the ``*_back`` arrays and one-sided surfaces look exactly as before.

The file is an ``.npz`` written atomically, with a format version, the source scene's
``content_hash()`` and a sha256 checksum over every array. :meth:`Solution.load` refuses a file
of another version, a corrupt file, or one made for another scene, with :class:`SolutionError`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..errors import SolutionError
from ..geometry.elements import ElementMesh, unique_ints
from ..output import atomic_path

FORMAT_VERSION = 2  # 2: back elements of two-sided surfaces (tri_element_back, *_back vertex arrays)
_MAGIC = "radiosity-cl solution"


def vertex_average(mesh: ElementMesh, values: np.ndarray, back: bool = False) -> np.ndarray:
    """Per-vertex (V', C) average of per-element *values*, weighted by element area over the
    distinct elements that use the vertex. *back*: the back side (each triangle's
    ``tri_element_back`` where it has one, else its front element)."""
    values = np.asarray(values, np.float64)
    V = len(mesh.scene.vertices)
    N = mesh.n_elements
    tri = mesh.scene.triangles.astype(np.int64)
    tri_el = mesh.tri_element
    if back:
        tri_el = np.where(mesh.tri_element_back >= 0, mesh.tri_element_back, mesh.tri_element)
    el = np.repeat(tri_el.astype(np.int64), 3)
    key = unique_ints(tri.ravel() * N + el)  # (vertex, element) pairs, each once, sorted
    v, e = key // N, key % N
    w = mesh.area.astype(np.float64)[e]
    wsum = np.bincount(v, w, V)
    out = np.stack([np.bincount(v, w * values[e, c], V) for c in range(values.shape[1])], 1)
    return (out / np.maximum(wsum, 1e-300)[:, None]).astype(np.float32)


@dataclasses.dataclass
class Solution:
    mesh: ElementMesh
    E: np.ndarray  # float32 (N, 3) emitted exitance
    B: np.ndarray  # float32 (N, 3) radiosity (exitance)
    H_direct: np.ndarray  # float32 (N, 3) sum_j F_ij E_j
    H_indirect: np.ndarray  # float32 (N, 3) sum_j F_ij (B_j - E_j)
    vertex_H_indirect: np.ndarray  # float32 (V', 3)
    vertex_B_reflected: np.ndarray  # float32 (V', 3): B - E per vertex
    vertex_H_indirect_back: np.ndarray  # float32 (V', 3): back side (= front where one-sided)
    vertex_B_reflected_back: np.ndarray  # float32 (V', 3): back side (= front where one-sided)
    stats: dict
    scene_hash: str
    form_factors: object = None  # FormFactors (in memory only; not saved)

    @classmethod
    def from_arrays(cls, mesh, E, B, H_direct, H_indirect, stats, form_factors=None):
        E, B = np.asarray(E, np.float32), np.asarray(B, np.float32)
        # both quantities in one call per side (each channel is averaged on its own): the pairing of
        # vertices with elements is the costly part (~0.3 s per call on the bathroom)
        both = np.concatenate([np.asarray(H_indirect, np.float64), (B - E).astype(np.float64)], 1)
        v = vertex_average(mesh, both)
        v_h, v_b = np.ascontiguousarray(v[:, :3]), np.ascontiguousarray(v[:, 3:])
        if mesh.n_back:
            v = vertex_average(mesh, both, back=True)
            v_hb, v_bb = np.ascontiguousarray(v[:, :3]), np.ascontiguousarray(v[:, 3:])
        else:
            v_hb, v_bb = v_h, v_b
        return cls(
            mesh=mesh,
            E=E,
            B=B,
            H_direct=np.asarray(H_direct, np.float32),
            H_indirect=np.asarray(H_indirect, np.float32),
            vertex_H_indirect=v_h,
            vertex_B_reflected=v_b,
            stats=stats,
            scene_hash=mesh.source_scene.content_hash(),
            form_factors=form_factors,
            vertex_H_indirect_back=v_hb,
            vertex_B_reflected_back=v_bb,
        )

    @property
    def n_elements(self) -> int:
        return self.mesh.n_elements

    # {{{ file

    def _arrays(self) -> dict:
        m, sc = self.mesh, self.mesh.scene
        a = dict(
            vertices=sc.vertices,
            triangles=sc.triangles,
            tri_shape=sc.tri_shape,
            shape_first_tri=np.array([s.first_tri for s in sc.shapes], np.int64),
            shape_tri_count=np.array([s.tri_count for s in sc.shapes], np.int64),
            tri_element=m.tri_element,
            area=m.area,
            normal=m.normal,
            centroid=m.centroid,
            shape=m.shape,
            bsdf=m.bsdf,
            rho=m.rho,
            emission=m.emission,
            corners=m.corners,
            kind=m.kind,
            elem_tri_start=m.elem_tri_start,
            elem_tris=m.elem_tris,
            target_area=np.array(m.target_area, np.float64),
            E=self.E,
            B=self.B,
            H_direct=self.H_direct,
            H_indirect=self.H_indirect,
            vertex_H_indirect=self.vertex_H_indirect,
            vertex_B_reflected=self.vertex_B_reflected,
            tri_element_back=m.tri_element_back,
            back_element=m.back_element,
            front_element=m.front_element,
            vertex_H_indirect_back=self.vertex_H_indirect_back,
            vertex_B_reflected_back=self.vertex_B_reflected_back,
        )
        for name in ("normals", "uvs", "vertices_close"):
            val = getattr(sc, name)
            if val is not None:
                a[name] = val
        quads = [s.quads if s.quads is not None else np.zeros((0, 4), np.int32) for s in sc.shapes]
        a["shape_has_quads"] = np.array([s.quads is not None for s in sc.shapes], bool)
        a["shape_quad_count"] = np.array([len(q) for q in quads], np.int64)
        a["shape_quads"] = np.concatenate(quads).astype(np.int32) if quads else np.zeros((0, 4), np.int32)
        return a

    @staticmethod
    def _checksum(arrays: dict, header: dict) -> str:
        h = hashlib.sha256(json.dumps(header, sort_keys=True).encode())
        for k in sorted(arrays):
            v = np.ascontiguousarray(arrays[k])
            h.update(k.encode())
            h.update(str(v.dtype).encode())
            h.update(str(v.shape).encode())
            h.update(v.tobytes())
        return h.hexdigest()

    def save(self, path):
        """Write the solution to *path* (.npz) atomically."""
        arrays = self._arrays()
        header = dict(
            magic=_MAGIC,
            format_version=FORMAT_VERSION,
            scene_hash=self.scene_hash,
            stats=_jsonable(self.stats),
        )
        checksum = self._checksum(arrays, header)
        header_json = json.dumps(dict(header, checksum=checksum))
        with atomic_path(path, "solution file") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, header=np.array(header_json), **arrays)
        return path

    @classmethod
    def load(cls, path, scene) -> Solution:
        """Read a solution file made for *scene* (refused otherwise, with :class:`SolutionError`)."""
        if Path(path).is_dir():
            raise SolutionError(f"{path}: is a directory, not a solution file")
        try:
            z = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise SolutionError(f"{path}: solution file not found") from None
        except OSError as exc:
            raise SolutionError(f"{path}: cannot read the solution file: {exc.strerror or exc}") from None
        except (ValueError, EOFError, zipfile.BadZipFile):
            # numpy's own message suggests allow_pickle=True: never for a file of unknown origin
            raise SolutionError(
                f"{path}: not a valid radiosity-cl solution file (not an .npz archive)"
            ) from None
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise SolutionError(
                f"{path}: not a valid radiosity-cl solution file (a single .npy array, not an .npz archive)"
            )
        try:
            with z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error):
            raise SolutionError(
                f"{path}: not a valid radiosity-cl solution file (a corrupt .npz archive)"
            ) from None
        if "header" not in data:
            raise SolutionError(f"{path}: not a radiosity-cl solution file (no header)")
        try:
            header = json.loads(str(data.pop("header")))
        except ValueError:
            raise SolutionError(f"{path}: corrupt solution header") from None
        if header.get("magic") != _MAGIC:
            raise SolutionError(f"{path}: not a radiosity-cl solution file")
        if header.get("format_version") != FORMAT_VERSION:
            raise SolutionError(
                f"{path}: solution format version {header.get('format_version')} is not supported "
                f"(this build reads version {FORMAT_VERSION}); run the radiosity pass again"
            )
        checksum = header.pop("checksum", None)
        if checksum != cls._checksum(data, header):
            raise SolutionError(f"{path}: checksum mismatch (the file is corrupt or was modified)")
        want = scene.content_hash()
        if header.get("scene_hash") != want:
            raise SolutionError(
                f"{path}: this solution was made for another scene (scene hash "
                f"{str(header.get('scene_hash'))[:12]}..., this scene {want[:12]}...); "
                f"run the radiosity pass for this scene"
            )
        mesh = _mesh_from_arrays(scene, data)
        return cls(
            mesh=mesh,
            E=data["E"],
            B=data["B"],
            H_direct=data["H_direct"],
            H_indirect=data["H_indirect"],
            vertex_H_indirect=data["vertex_H_indirect"],
            vertex_B_reflected=data["vertex_B_reflected"],
            stats=header.get("stats", {}),
            scene_hash=want,
            vertex_H_indirect_back=data["vertex_H_indirect_back"],
            vertex_B_reflected_back=data["vertex_B_reflected_back"],
        )

    # }}}


def _mesh_from_arrays(scene, d) -> ElementMesh:
    shapes = []
    qstart = np.r_[0, np.cumsum(d["shape_quad_count"])]
    for i, s in enumerate(scene.shapes):
        quads = d["shape_quads"][qstart[i] : qstart[i + 1]] if d["shape_has_quads"][i] else None
        shapes.append(
            dataclasses.replace(
                s, first_tri=int(d["shape_first_tri"][i]), tri_count=int(d["shape_tri_count"][i]), quads=quads
            )
        )
    refined = dataclasses.replace(
        scene,
        vertices=d["vertices"],
        triangles=d["triangles"],
        tri_shape=d["tri_shape"],
        shapes=shapes,
        normals=d.get("normals"),
        uvs=d.get("uvs"),
        vertices_close=d.get("vertices_close"),
        source_emitters=scene.n_finite_emitters(),
    )
    return ElementMesh(
        scene=refined,
        source_scene=scene,
        tri_element=d["tri_element"],
        area=d["area"],
        normal=d["normal"],
        centroid=d["centroid"],
        shape=d["shape"],
        bsdf=d["bsdf"],
        rho=d["rho"],
        emission=d["emission"],
        corners=d["corners"],
        kind=d["kind"],
        elem_tri_start=d["elem_tri_start"],
        elem_tris=d["elem_tris"],
        target_area=float(d["target_area"]),
        tri_element_back=d["tri_element_back"],
        back_element=d["back_element"],
        front_element=d["front_element"],
    )


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x
