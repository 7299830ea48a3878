"""A script that makes a multi-device context at its top level, without the `__main__` guard that
spawned workers need, gets an error that says so (not only "every device failed")."""

import os
import subprocess
import sys
import textwrap

from tests.conftest import ROOT

SCRIPT = textwrap.dedent(
    """
    import radiosity_cl
    from radiosity_cl import Context
    from radiosity_cl.render import api
    scene = radiosity_cl.load_file({scene!r})
    ctx = Context("cpu:split=2")
    api.render(ctx, scene, method="direct", width=8, height=8, spp=1)
    print("rendered")
    """
)


def test_unguarded_script_gets_the_main_guard_hint(tmp_path):
    env = dict(os.environ, RADIOSITY_CL_POOL="processes")  # the suite's conftest picks threads
    script = tmp_path / "unguarded.py"
    script.write_text(SCRIPT.format(scene=str(ROOT / "scenes" / "cornell_box" / "scene.xml")))
    r = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
    )
    assert r.returncode != 0 and "rendered" not in r.stdout
    last = r.stderr.strip().splitlines()[-1]
    assert "every device of the pool failed" in last and 'if __name__ == "__main__":' in last, last
    # guarded, the same script renders
    guarded = tmp_path / "guarded.py"
    body = textwrap.indent(SCRIPT.format(scene=str(ROOT / "scenes" / "cornell_box" / "scene.xml")), "    ")
    guarded.write_text('if __name__ == "__main__":\n' + body)
    r = subprocess.run(
        [sys.executable, str(guarded)], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
    )
    assert r.returncode == 0 and "rendered" in r.stdout, r.stderr[-2000:]
