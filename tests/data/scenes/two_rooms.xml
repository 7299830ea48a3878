<?xml version="1.0" encoding="utf-8"?>
<!-- Two rooms side by side (x < 0 lit, x > 0 dark), split by a zero-thickness two-sided wall at
     x = 0 that spans the full depth and height. The floor, the ceiling, the back and the front
     wall are each ONE rectangle spanning both rooms, as interiors are usually modelled; the
     light hangs in the lit room only. Nothing reaches the dark room: an unbiased render of it is
     exactly 0 (Mitsuba 3 and `path` agree). A radiosity mesh whose elements straddle the wall's
     base, or whose vertex values are averaged across it, makes the dark room glow (the classic
     leak: Baum, Mann, Smith, Winget 1991; Lischinski, Tampieri, Greenberg 1992).
     `-D wall_x=...` moves the partition (the rooms stay closed). The default camera stands in the dark room; `-D origin=... -D target=...` moves it (e.g.
     origin="-1.8, 1.6, 0.85" target="0, 0.4, -0.4" looks at the lit room). Tests:
     tests/render/test_leaks.py. -->
<scene version="3.0.0">
    <default name="width" value="48"/>
    <default name="height" value="32"/>
    <default name="spp" value="16"/>
    <default name="max_depth" value="-1"/>
    <default name="origin" value="1.8, 1.6, 0.85"/>
    <default name="target" value="0, 0.4, -0.4"/>
    <default name="wall_x" value="0"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="80"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="$origin" target="$target" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.7, 0.7, 0.7"/>
    </bsdf>
    <bsdf type="twosided" id="partition_bsdf">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7, 0.7, 0.7"/>
        </bsdf>
    </bsdf>

    <!-- floor y = 0, x in [-2, 2], z in [-1, 1], normal +y -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale x="2" y="1"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- ceiling y = 2, normal -y -->
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <scale x="2" y="1"/>
            <rotate x="1" angle="90"/>
            <translate y="2"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- back wall z = -1, normal +z -->
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <scale x="2" y="1"/>
            <translate y="1" z="-1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- front wall z = 1, normal -z -->
    <shape type="rectangle" id="front">
        <transform name="to_world">
            <scale x="2" y="1"/>
            <rotate y="1" angle="180"/>
            <translate y="1" z="1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- left wall x = -2, normal +x -->
    <shape type="rectangle" id="left">
        <transform name="to_world">
            <rotate y="1" angle="90"/>
            <translate x="-2" y="1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- right wall x = 2, normal -x -->
    <shape type="rectangle" id="right">
        <transform name="to_world">
            <rotate y="1" angle="-90"/>
            <translate x="2" y="1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- the partition x = 0 (front face towards the dark room), two-sided -->
    <shape type="rectangle" id="partition">
        <transform name="to_world">
            <rotate y="1" angle="90"/>
            <translate x="$wall_x" y="1"/>
        </transform>
        <ref id="partition_bsdf"/>
    </shape>
    <!-- the light: 0.6 x 0.6 under the lit room's ceiling, facing down -->
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale value="0.3"/>
            <rotate x="1" angle="90"/>
            <translate x="-1" y="1.95"/>
        </transform>
        <ref id="white"/>
        <emitter type="area">
            <rgb name="radiance" value="20, 20, 20"/>
        </emitter>
    </shape>
</scene>
