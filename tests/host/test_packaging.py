"""The kernels ship as package data: a wheel built from this tree holds every kernels/*.cl and *.h,
and the source checkout finds them without installation."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow  # builds a wheel: ~25 s on a clean machine
def test_wheel_contains_every_kernel_source(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.fail(f"pip wheel failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    (wheel,) = tmp_path.glob("radiosity_cl-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    sources = sorted(p.name for p in (ROOT / "kernels").iterdir() if p.suffix in (".cl", ".h"))
    assert sources
    missing = [s for s in sources if f"radiosity_cl/kernels/{s}" not in names]
    assert not missing, f"kernel sources missing from the wheel: {missing}"
    packages = {n.split("/")[1] for n in names if n.startswith("radiosity_cl/") and n.count("/") >= 2}
    on_disk = {p.name for p in (ROOT / "radiosity_cl").iterdir() if (p / "__init__.py").is_file()}
    assert on_disk <= packages, f"sub-packages missing from the wheel: {sorted(on_disk - packages)}"


def test_source_checkout_finds_kernels():
    code = "import radiosity_cl.device.programs as p; print(p.kernel_dir())"
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        check=True,
    )
    assert Path(r.stdout.strip()) == ROOT / "kernels"


#: import name -> distribution name, where they differ
_DIST = {"PIL": "pillow", "OpenEXR": "OpenEXR", "Imath": "OpenEXR"}


def test_module_level_imports_are_install_requires():
    """Every third-party module the package imports at module level (so a plain install needs it) is
    in setup.cfg's install_requires; optional peers must be imported inside the functions that use
    them. (scipy was imported at module level by geometry/split.py and the solvers while only the test
    extras listed it.)"""
    import ast
    import configparser
    import re
    import sys

    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    reqs = {
        re.split(r"[<>=!\[; ]", ln.strip(), maxsplit=1)[0].lower()
        for ln in cfg["options"]["install_requires"].splitlines()
        if ln.strip() and not ln.strip().startswith("#")
    }
    missing = {}
    for path in sorted((ROOT / "radiosity_cl").rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for node in tree.body:  # module level only (not inside functions or try blocks)
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top in ("radiosity_cl", "__future__"):
                    continue
                if _DIST.get(top, top).lower() not in reqs:
                    missing.setdefault(top, []).append(str(path.relative_to(ROOT)))
    assert not missing, missing
