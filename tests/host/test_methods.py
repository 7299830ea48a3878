"""The render-method registry (radiosity_cl/render/methods.py) is consistent with the kernels,
the solution type and the command lines that read it.

Oracle: the kernel source (each method's define is one kernels/render.cl documents), the
Solution dataclass's fields, and the parsers the CLI and bench build (their choices and
defaults are the registry's, not a copy).
"""

from __future__ import annotations

import argparse
import dataclasses

import pytest
from conftest import ROOT

from radiosity_cl.errors import RadiosityError
from radiosity_cl.radiosity.solution import Solution
from radiosity_cl.render import methods


def test_records_match_kernels_and_solution():
    source = (ROOT / "kernels" / "render.cl").read_text()
    fields = {f.name for f in dataclasses.fields(Solution)}
    assert len(set(methods.names())) == len(methods.ALL)
    assert len({m.define for m in methods.ALL}) == len(methods.ALL)
    for m in methods.ALL:
        assert m.define in source, m.name
        assert (m.vertex_key is not None) == m.needs_solution, m.name
        if m.vertex_key:
            assert m.vertex_key in fields and m.vertex_key + "_back" in fields, m.name
        assert m.extra_pass in (None, methods.REICHERT_GATHER, methods.IRRADIANCE_CACHE), m.name
        assert m.spp >= 1 and m.shadow_rays >= 1 and (m.max_depth == -1 or m.max_depth >= 1), m.name
        assert m.description and "\n" not in m.description, m.name
    assert methods.DEFAULT in methods.METHODS


def test_lookup_and_filters():
    assert methods.get("path").max_depth == -1
    with pytest.raises(RadiosityError, match="unknown render method 'nope'.*two-pass"):
        methods.get("nope")
    radiosity = methods.names(needs_solution=True)
    assert radiosity and all(methods.get(n).needs_solution for n in radiosity)
    rest = methods.names(needs_solution=False)
    assert sorted(radiosity + rest) == sorted(methods.names())
    assert "normals" not in methods.names(debug=False)
    with pytest.raises(TypeError, match="no field"):
        methods.names(kernel="x")


def test_command_lines_read_the_registry():
    pytest.importorskip("pyopencl")  # render/cli.py imports the buffer packing
    from radiosity_cl.bench import cli as bench_cli
    from radiosity_cl.bench import report, runner
    from radiosity_cl.render import cli as render_cli

    p = argparse.ArgumentParser()
    render_cli.add_render_options(p)
    action = next(a for a in p._actions if a.dest == "method")
    assert tuple(action.choices) == methods.names() and action.default == methods.DEFAULT
    for m in methods.ALL:
        assert m.description in action.help
    assert runner.ALL_METHODS == methods.names(debug=False)
    assert runner.RADIOSITY_METHODS == set(methods.names(needs_solution=True))
    assert bench_cli.DEFAULT_METHODS.split(",") == list(methods.names(debug=False))
    assert all(report.METHOD_COLORS[n] for n in methods.names())
