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
