"""XML blocks the scene generators share (one sensor block, written one way).

Why: cornell_box/make_scene.py, cornell_glossy/convert.py and tools/convert_glb.py all emit the same
perspective sensor with `$spp`/`$width`/`$height` parameters and a box filter; this is its one copy.
"""
from __future__ import annotations


def sensor_lines(fov: str, fov_axis: str, origin: str, target: str, up: str) -> list[str]:
    """The `<sensor>` element (4-space indented) for already formatted values."""
    return [
        '    <sensor type="perspective">',
        f'        <float name="fov" value="{fov}"/>',
        f'        <string name="fov_axis" value="{fov_axis}"/>',
        '        <transform name="to_world">',
        f'            <lookat origin="{origin}" target="{target}" up="{up}"/>',
        "        </transform>",
        '        <sampler type="independent">',
        '            <integer name="sample_count" value="$spp"/>',
        "        </sampler>",
        '        <film type="hdrfilm">',
        '            <integer name="width" value="$width"/>',
        '            <integer name="height" value="$height"/>',
        '            <rfilter type="box"/>',
        "        </film>",
        "    </sensor>",
    ]
