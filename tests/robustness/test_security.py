"""Security (issue 7 §4): scene files are data, never code, and never make the loader reach out.

Oracles (by construction of each file in tests/data/robustness):
- XML entities and external references are refused with one clear SceneError, without
  expanding anything (billion laughs: 10^9 'lol's if expanded; the refusal must be instant) or
  reading the referenced file (/etc/passwd never appears in a message). The corpus's two-level
  entity file is tests/data/bad/entity_expansion.xml (tests/host/test_scene_bad.py).
- Relative file names resolve against the scene file's folder, whatever the working directory.
  What the engine does with '..' and absolute paths (documented here, see the report): both are
  followed, like Mitsuba (a scene may use meshes anywhere the user can read); a file that is not a
  mesh is refused as a mesh, and its content is not echoed.
- Nothing in a scene executes: processing instructions, shell syntax in file names and Python in
  a parameter value create no file.
- Sizes read from files are bounded before allocation: a PLY header claiming 10^12 vertices (the
  corpus has 10^12 faces: huge_header.ply), a PNG header claiming 10^10 pixels.
"""

from __future__ import annotations

import time
import warnings

import pytest

import radiosity_cl
from radiosity_cl.errors import SceneError
from radiosity_cl.scene import loader
from radiosity_cl.scene.loader import SceneWarning
from tests.conftest import DATA

HERE = DATA / "robustness"


def _refused(path, *reasons, named=None):
    """Loading *path* fails fast with one line naming *named* (default: the scene file)."""
    t0 = time.perf_counter()
    with pytest.raises(SceneError) as info:
        radiosity_cl.load_file(path)
    assert time.perf_counter() - t0 < 5.0
    msg = str(info.value)
    assert "\n" not in msg and (named or path.name) in msg, msg
    for r in reasons:
        assert r in msg, msg
    assert "root:" not in msg  # no line of /etc/passwd echoed
    return msg


@pytest.mark.parametrize(
    "name, reason",
    [
        ("billion_laughs.xml", "refused XML"),
        ("external_entity.xml", "refused XML"),
        ("external_dtd.xml", "refused XML"),
        ("parameter_entity.xml", "refused XML"),
        ("xinclude.xml", "xmlns:xi"),
    ],
)
def test_entities_and_external_references_refused(name, reason):
    _refused(HERE / name, reason)


def test_paths_resolve_relative_to_the_scene_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a working directory with nothing in it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        here = radiosity_cl.load_file(HERE / "paths" / "here.xml")
        up = radiosity_cl.load_file(HERE / "paths" / "sub" / "up.xml")
    # '..' is followed (documented behaviour): the same mesh either way
    assert len(here.triangles) == len(up.triangles) == 4 + 2
    assert here.content_hash() == up.content_hash()


def test_absolute_path_to_a_non_mesh_is_refused_without_echo():
    msg = _refused(HERE / "paths" / "absolute.xml", "/etc/passwd", "no triangles")
    assert "absolute.xml" in msg


PAYLOADS = {
    "processing instruction": '<?python import os; os.system("touch PWNED_pi")?>'
    '<scene version="3.0.0"><shape type="rectangle"/></scene>',
    "subshell file name": '<scene version="3.0.0"><shape type="obj">'
    '<string name="filename" value="$(touch PWNED_subshell).obj"/></shape></scene>',
    "backtick file name": '<scene version="3.0.0"><shape type="obj">'
    '<string name="filename" value="`touch PWNED_backtick`.obj"/></shape></scene>',
    "pipe file name": '<scene version="3.0.0"><shape type="obj">'
    '<string name="filename" value="|touch PWNED_pipe"/></shape></scene>',
    "python in a value": '<scene version="3.0.0"><default name="p" value="__import__(\'os\').system(\'touch '
    'PWNED_value\') or 1"/><shape type="rectangle"><float name="x" value="$p"/></shape>'
    "</scene>",
}


@pytest.mark.parametrize("name", list(PAYLOADS))
def test_nothing_in_a_scene_executes(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        try:
            loader.load_string(PAYLOADS[name], base_dir=tmp_path)
        except SceneError:
            pass  # refusing is fine; running is not
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("PWNED")]
    assert not [p for p in HERE.iterdir() if p.name.startswith("PWNED")]


def test_no_execution_file_from_the_cli(tmp_path, capsys, monkeypatch):
    from radiosity_cl import cli

    monkeypatch.chdir(tmp_path)
    rc = cli.main(["render", str(HERE / "no_execution.xml"), "--quiet", "-o", str(tmp_path / "o.exr")])
    assert rc == 2
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "name, reasons",
    [
        ("huge_vertices.xml", ["huge_vertices.ply", "1000000000000 vertex"]),
        ("bomb_texture.xml", ["bomb.png", "exceeds limit"]),
    ],
)
def test_sizes_bounded_before_allocation(name, reasons):
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    _refused(HERE / name, *reasons[1:], named=reasons[0])
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert grown_kib < 200 * 1024  # nothing near the claimed size was allocated


def test_oversized_xml_refused_by_size_before_reading(tmp_path):
    from radiosity_cl.scene.xml import MAX_XML_BYTES

    big = tmp_path / "big.xml"
    with open(big, "wb") as fh:  # sparse: costs no disk or memory
        fh.write(b'<scene version="3.0.0">')
        fh.truncate(MAX_XML_BYTES + 1)
    _refused(big, "refusing more than")


def test_ascii_ply_face_list_count_checked():
    _refused(HERE / "long_face_list.xml", "long_face_list.ply")
