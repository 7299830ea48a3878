"""XML blocks the scene generators share (one sensor block, written one way).

Why: cornell_box/make_scene.py, cornell_glossy/convert.py and tools/convert_glb.py all open the scene
with the same `$width`/`$height`/`$spp`/`$max_depth` defaults and `path` integrator, and emit the same
perspective sensor with a box filter; these are their one copies.
"""

from __future__ import annotations


def scene_open_lines(width, height, spp=64) -> list[str]:
    """`<scene>` with its parameter defaults and the `path` integrator, then a blank line."""
    return [
        '<scene version="3.0.0">',
        f'    <default name="width" value="{width}"/>',
        f'    <default name="height" value="{height}"/>',
        f'    <default name="spp" value="{spp}"/>',
        '    <default name="max_depth" value="-1"/>',
        "",
        '    <integrator type="path">',
        '        <integer name="max_depth" value="$max_depth"/>',
        "    </integrator>",
        "",
    ]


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
