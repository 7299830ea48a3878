"""Mutated scene, OBJ and PLY inputs never crash the loader: a Scene or a SceneError, nothing else.

Oracle: the contract itself (issue 7: every bad input ends in one clear SceneError, never a
traceback). Hypothesis mutates valid files (deletions, insertions, byte flips) with a fixed
seed and a bounded number of examples.
"""

from __future__ import annotations

import warnings

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from radiosity_cl.errors import SceneError
from radiosity_cl.scene.loader import SceneWarning, load_string
from tests.conftest import DATA

SCENES = DATA / "scenes"
XML = """<scene version="3.0.0">
  <default name="spp" value="4"/>
  <bsdf type="diffuse" id="w"><rgb name="reflectance" value="0.5, 0.4, 0.3"/></bsdf>
  <shape type="rectangle"><ref id="w"/><emitter type="area"><rgb name="radiance" value="1"/></emitter>
    <transform name="to_world"><rotate x="1" angle="90"/><translate value="0, 1, 0"/></transform></shape>
  <shape type="obj"><string name="filename" value="strip.obj"/></shape>
  <shape type="sphere"><float name="radius" value="0.5"/><bsdf type="roughplastic"/></shape>
  <sensor type="perspective"><float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
    <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
    <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/></film></sensor>
</scene>"""

SETTINGS = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for kind, pos, payload in ops:
        if not b:
            break
        i = pos % len(b)
        if kind == 0:
            del b[i : i + 1 + len(payload)]
        elif kind == 1:
            b[i:i] = payload
        else:
            b[i] = payload[0] if payload else 0
    return bytes(b)


OPS = st.lists(
    st.tuples(st.integers(0, 2), st.integers(0, 1 << 20), st.binary(min_size=0, max_size=6)),
    min_size=1,
    max_size=4,
)


def outcome(fn):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        try:
            fn()
        except SceneError as exc:
            assert "\n" not in str(exc) or "malformed" in str(exc)
            return "error"
    return "ok"


@SETTINGS
@given(OPS)
def test_mutated_xml(ops):
    text = mutate(XML.encode(), ops)
    outcome(lambda: load_string(text.decode("utf-8", "replace"), base_dir=SCENES))


@SETTINGS
@given(OPS)
def test_mutated_obj(tmp_path_factory, ops):
    d = tmp_path_factory.mktemp("obj")
    (d / "m.obj").write_bytes(mutate((SCENES / "strip.obj").read_bytes(), ops))
    outcome(
        lambda: load_string(
            '<scene version="3.0.0"><shape type="obj"><string name="filename" value="m.obj"/>'
            "</shape></scene>",
            base_dir=d,
        )
    )


@SETTINGS
@given(OPS, st.sampled_from(["square_ascii.ply", "tetra_binary.ply"]))
def test_mutated_ply(tmp_path_factory, ops, name):
    d = tmp_path_factory.mktemp("ply")
    (d / "m.ply").write_bytes(mutate((SCENES / name).read_bytes(), ops))
    outcome(
        lambda: load_string(
            '<scene version="3.0.0"><shape type="ply"><string name="filename" value="m.ply"/>'
            "</shape></scene>",
            base_dir=d,
        )
    )
