"""Command-line traps (issue 19 item 5): each case ends in one clear line and exit code 2, or a
note, never a silent change of meaning or a traceback; output files get the umask's mode; a
scene file's own defaults (sample_count, max_depth, seed) are used unless a flag overrides them.

Oracles: the exit code and stderr line themselves; the file mode against 0666 & ~umask computed
here; the spp and max_depth a render reports against the values written into the scene file.
"""

from __future__ import annotations

import os
import pickle
import re
import stat
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from radiosity_cl import cli
from radiosity_cl.output import OutputError, atomic_path, check_writable
from tests.conftest import DATA, ROOT

CORNELL_SMALL = DATA / "render" / "cornell_small.xml"


def run_cli(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    return rc, err


def one_error_line(err, *words):
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("radiosity-cl: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def render_argv(out, *extra, scene=CORNELL_SMALL):
    return [
        "render",
        scene,
        "--method",
        "direct",
        "--width",
        "4",
        "--height",
        "4",
        "--spp",
        "1",
        "--quiet",
        "-o",
        out,
        *extra,
    ]


# {{{ size and option combinations


@pytest.mark.parametrize("opt", ["--width", "--height"])
@pytest.mark.parametrize("value", ["0", "-5"])
def test_zero_or_negative_size_is_refused(capsys, tmp_path, opt, value):
    argv = [a for a in render_argv(tmp_path / "o.exr") if a not in ("--width", "--height", "4")]
    rc, err = run_cli(capsys, *argv, opt, value)
    assert rc == 2
    one_error_line(err, opt, value)
    assert not (tmp_path / "o.exr").exists()


def test_aov_with_png_is_refused(capsys, tmp_path):
    rc, err = run_cli(capsys, *render_argv(tmp_path / "o.png", "--aov", "albedo,normal"))
    assert rc == 2
    one_error_line(err, "--aov", ".exr")
    assert not (tmp_path / "o.png").exists()


def test_elements_with_solution_is_refused(capsys, tmp_path):
    rc, err = run_cli(
        capsys, *render_argv(tmp_path / "o.exr", "--solution", tmp_path / "s.npz", "--elements", "50")
    )
    assert rc == 2
    one_error_line(err, "--elements", "--solution")


# }}}

# {{{ files that cannot be written or read


def test_output_under_proc_is_one_line(capsys):
    rc, err = run_cli(capsys, *render_argv("/proc/x.png"))
    assert rc == 2
    one_error_line(err, "/proc/x.png")


def test_output_under_a_file_is_one_line(capsys, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("x")
    rc, err = run_cli(capsys, *render_argv(readme / "x.png"))
    assert rc == 2
    one_error_line(err, str(readme), "not a directory")
    assert readme.read_text() == "x"


def test_output_that_is_a_directory_is_one_line(capsys, tmp_path):
    (tmp_path / "d.png").mkdir()
    rc, err = run_cli(capsys, *render_argv(tmp_path / "d.png"))
    assert rc == 2
    one_error_line(err, "is a directory")


def test_stats_file_that_cannot_be_written_is_found_before_rendering(capsys, tmp_path):
    rc, err = run_cli(capsys, *render_argv(tmp_path / "o.exr", "--stats", "/proc/s.json"))
    assert rc == 2
    one_error_line(err, "stats file", "/proc/s.json")
    assert not (tmp_path / "o.exr").exists()


def test_solve_output_that_cannot_be_written(capsys, tmp_path):
    f = tmp_path / "f"
    f.write_text("")
    rc, err = run_cli(capsys, "solve", CORNELL_SMALL, "--elements", "20", "-o", f / "s.npz")
    assert rc == 2
    one_error_line(err, "solution file", "not a directory")


@pytest.mark.parametrize("command", ["render", "solve"])
def test_directory_as_scene_says_so(capsys, tmp_path, command):
    argv = (
        render_argv(tmp_path / "o.exr", scene=tmp_path)
        if command == "render"
        else ["solve", tmp_path, "-o", tmp_path / "s.npz"]
    )
    rc, err = run_cli(capsys, *argv)
    assert rc == 2
    one_error_line(err, str(tmp_path), "is a directory")


def test_missing_scene_still_says_no_such_file(capsys, tmp_path):
    rc, err = run_cli(capsys, *render_argv(tmp_path / "o.exr", scene=tmp_path / "nope.xml"))
    assert rc == 2
    one_error_line(err, "nope.xml", "no such scene file")


def _truncated_npz(path):
    np.savez_compressed(path, a=np.arange(1000.0))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _corrupt_member(path):
    with zipfile.ZipFile(path, "w") as z:  # a zip whose member is not an .npy array
        z.writestr("header.npy", b"\x93NUMPY garbage")


CORRUPT = {
    "text": lambda p: p.write_text("not a solution\n"),
    "pickle": lambda p: p.write_bytes(pickle.dumps({"B": [1, 2, 3]})),
    "npy": lambda p: np.save(open(p, "wb"), np.zeros(3)),
    "truncated": _truncated_npz,
    "bad member": _corrupt_member,
    "empty": lambda p: p.write_bytes(b""),
}


@pytest.mark.parametrize("kind", list(CORRUPT))
def test_corrupt_solution_names_the_file_without_numpy_advice(capsys, tmp_path, kind):
    sol = tmp_path / "sol.npz"
    CORRUPT[kind](sol)
    rc, err = run_cli(capsys, *render_argv(tmp_path / "o.exr", "--method", "two-pass", "--solution", sol))
    assert rc == 2
    line = one_error_line(err, str(sol), "solution")
    assert "not a valid" in line or "not a radiosity-cl" in line, line
    assert "pickle" not in line.lower(), line


def test_solution_that_is_a_directory(capsys, tmp_path):
    rc, err = run_cli(
        capsys, *render_argv(tmp_path / "o.exr", "--method", "two-pass", "--solution", tmp_path)
    )
    assert rc == 2
    one_error_line(err, "is a directory")


def test_solve_refuses_a_name_without_npz(capsys, tmp_path):
    rc, err = run_cli(capsys, "solve", CORNELL_SMALL, "--elements", "20", "-o", tmp_path / "s.txt")
    assert rc == 2
    one_error_line(err, "s.txt", ".npz")
    assert not list(tmp_path.iterdir())


# }}}

# {{{ file modes


@pytest.fixture
def umask():
    old = os.umask(0o022)
    os.umask(old)

    def set_(m):
        os.umask(m)

    yield set_
    os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_atomic_output_mode_follows_the_umask(tmp_path, umask, mask):
    umask(mask)
    out = tmp_path / "a" / "x.json"
    with atomic_path(out) as tmp:
        Path(tmp).write_text("{}")
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask
    assert [p.name for p in out.parent.iterdir()] == ["x.json"]  # no temporary left behind


def test_check_writable_leaves_nothing_behind(tmp_path):
    check_writable(tmp_path / "new" / "x.png")
    assert not list((tmp_path / "new").iterdir())
    with pytest.raises(OutputError, match="is a directory"):
        check_writable(tmp_path)


def test_rendered_image_solution_and_stats_get_the_umask_mode(capsys, tmp_path, umask):
    umask(0o022)
    rc, err = run_cli(capsys, *render_argv(tmp_path / "o.png", "--stats", tmp_path / "s.json"))
    assert rc == 0, err
    for name in ("o.png", "s.json"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644, name
    rc, err = run_cli(
        capsys,
        "solve",
        CORNELL_SMALL,
        "--elements",
        "20",
        "--rays-per-element",
        "16",
        "-o",
        tmp_path / "s.npz",
    )
    assert rc == 0, err
    assert stat.S_IMODE((tmp_path / "s.npz").stat().st_mode) == 0o644


# }}}

# {{{ the scene's own defaults


def _stats(capsys, tmp_path, *extra, scene=CORNELL_SMALL, method="direct"):
    argv = [a for a in render_argv(tmp_path / "o.exr", scene=scene) if a not in ("--spp", "1")]
    argv[argv.index("direct")] = method
    rc, err = run_cli(capsys, *argv, "--stats", tmp_path / "s.json", *extra)
    assert rc == 0, err
    import json

    return json.loads((tmp_path / "s.json").read_text())


def test_define_spp_sets_the_default_spp(capsys, tmp_path):
    assert _stats(capsys, tmp_path, "-D", "spp=3")["spp"] == 3  # the file's sample_count = $spp


def test_spp_flag_beats_the_files_sample_count(capsys, tmp_path):
    assert _stats(capsys, tmp_path, "-D", "spp=3", "--spp", "2")["spp"] == 2


def test_file_without_sample_count_uses_the_method_default(capsys, tmp_path):
    from radiosity_cl.render import methods

    text = re.sub(r"<sampler.*?</sampler>", "", CORNELL_SMALL.read_text(), flags=re.S)
    text = text.replace('<default name="spp" value="64"/>', "")
    scene = tmp_path / "nospp.xml"
    scene.write_text(text)
    assert _stats(capsys, tmp_path, scene=scene)["spp"] == methods.get("direct").spp


def test_path_uses_the_files_max_depth_unless_given(capsys, tmp_path):
    assert _stats(capsys, tmp_path, "-D", "spp=1", "-D", "max_depth=3", method="path")["max_depth"] == 3
    assert (
        _stats(capsys, tmp_path, "-D", "spp=1", "-D", "max_depth=3", "--max-depth", "2", method="path")[
            "max_depth"
        ]
        == 2
    )


def test_api_render_defaults_follow_the_file(ctx):
    import radiosity_cl

    scene = radiosity_cl.load_file(CORNELL_SMALL, spp=2, max_depth=4, width=4, height=4)
    _, aovs = ctx.render(scene, method="path", info=True)
    info = aovs["_info"]
    assert (info.spp, info.max_depth) == (2, 4)
    _, aovs = ctx.render(scene, method="path", spp=1, max_depth=2, info=True)
    assert (aovs["_info"].spp, aovs["_info"].max_depth) == (1, 2)


def test_crop_window_renders_the_crop(ctx, tmp_path):
    """The crop is rendered alone and looks like the same region of the full image (box filter,
    enough samples that the mean over the crop agrees within a few percent)."""
    import radiosity_cl

    text = CORNELL_SMALL.read_text().replace(
        '<integer name="height" value="$height"/>',
        '<integer name="height" value="$height"/><integer name="crop_offset_x" value="10"/>'
        '<integer name="crop_offset_y" value="6"/><integer name="crop_width" value="12"/>'
        '<integer name="crop_height" value="20"/>',
    )
    full = radiosity_cl.load_file(CORNELL_SMALL, spp=16)
    cropped = radiosity_cl.load_string(text, base_dir=CORNELL_SMALL.parent, spp=16)
    a, _ = ctx.render(full, method="direct", seed=1)
    b, _ = ctx.render(cropped, method="direct", seed=2)
    assert b.shape == (20, 12, 3)
    region = a[6:26, 10:22]
    assert np.allclose(b.mean(axis=(0, 1)), region.mean(axis=(0, 1)), rtol=0.05), (
        b.mean((0, 1)),
        region.mean((0, 1)),
    )
    # the structure matches pixel by pixel far better than a shifted window would
    err = np.abs(b - region).mean()
    shifted = np.abs(b - a[6:26, 12:24]).mean()
    assert err < 0.5 * shifted, (err, shifted)


# }}}


def test_quick_start_output_is_ignored_by_git():
    readme = (ROOT / "README.md").read_text()
    m = re.search(r"radiosity-cl render scenes/cornell_box/scene\.xml -o (\S+)", readme)
    assert m, "Quick start command not found"
    out = m.group(1)
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    r = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "-q", out], capture_output=True)
    assert r.returncode == 0, f"{out} would be left untracked in the checkout"


def test_cli_crop_window_image_size(capsys, tmp_path):
    text = CORNELL_SMALL.read_text().replace(
        '<integer name="height" value="$height"/>',
        '<integer name="height" value="$height"/><integer name="crop_offset_x" value="4"/>'
        '<integer name="crop_width" value="9"/><integer name="crop_height" value="7"/>',
    )
    scene = tmp_path / "crop.xml"  # the file names no meshes: it loads from anywhere
    scene.write_text(text)
    argv = [a for a in render_argv(tmp_path / "o.exr", scene=scene) if a not in ("--width", "--height", "4")]
    rc, err = run_cli(capsys, *argv, "--stats", tmp_path / "s.json")
    assert rc == 0, err
    import json

    d = json.loads((tmp_path / "s.json").read_text())
    assert (d["width"], d["height"]) == (9, 7)
