<?xml version="1.0" encoding="utf-8"?>
<!-- A closed 2 x 2 x 2 room whose light reaches the diffuse walls largely by way of non-diffuse
     surfaces: a glossy floor (rough plastic, GGX alpha 0.1), an ideal mirror over most of the right
     wall, a rough aluminium box (GGX alpha 0.15) on the floor; diffuse walls and ceiling, a small
     light on the ceiling. Paths L S+ D (the light through the mirror or off the floor onto a
     wall) and L D S D carry a large share of the light on the walls, so a first pass that stops at
     non-diffuse surfaces renders clearly darker than `path` (extended form factors: Wallace,
     Cohen, Greenberg 1987). Tests: tests/render/test_glossy_room.py. -->
<scene version="3.0.0">
    <default name="width" value="32"/>
    <default name="height" value="24"/>
    <default name="spp" value="16"/>
    <default name="max_depth" value="-1"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="75"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="-0.3, 1.1, 0.95" target="0.2, 0.7, -1" up="0, 1, 0"/>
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
    <bsdf type="diffuse" id="red">
        <rgb name="reflectance" value="0.7, 0.25, 0.2"/>
    </bsdf>
    <bsdf type="diffuse" id="green">
        <rgb name="reflectance" value="0.2, 0.6, 0.25"/>
    </bsdf>
    <bsdf type="roughplastic" id="floor_bsdf">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.1"/>
        <float name="int_ior" value="1.5"/>
        <rgb name="diffuse_reflectance" value="0.35, 0.35, 0.4"/>
    </bsdf>
    <bsdf type="conductor" id="mirror"/>
    <bsdf type="roughconductor" id="aluminium">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.15"/>
        <rgb name="eta" value="1.65746, 0.880369, 0.521229"/>
        <rgb name="k" value="9.22387, 6.26952, 4.837"/>
    </bsdf>

    <!-- floor y = 0, normal +y -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
        </transform>
        <ref id="floor_bsdf"/>
    </shape>
    <!-- ceiling y = 2, normal -y -->
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <rotate x="1" angle="90"/>
            <translate y="2"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- back wall z = -1, normal +z -->
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <translate y="1" z="-1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- front wall z = 1, normal -z -->
    <shape type="rectangle" id="front">
        <transform name="to_world">
            <rotate y="1" angle="180"/>
            <translate y="1" z="1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- left wall x = -1, normal +x -->
    <shape type="rectangle" id="left">
        <transform name="to_world">
            <rotate y="1" angle="90"/>
            <translate x="-1" y="1"/>
        </transform>
        <ref id="red"/>
    </shape>
    <!-- right wall x = 1, normal -x -->
    <shape type="rectangle" id="right">
        <transform name="to_world">
            <rotate y="1" angle="-90"/>
            <translate x="1" y="1"/>
        </transform>
        <ref id="green"/>
    </shape>
    <!-- the mirror, 1 cm in front of the right wall: z in [-0.8, 0.8], y in [0.2, 1.8] -->
    <shape type="rectangle" id="mirror_pane">
        <transform name="to_world">
            <scale x="0.8" y="0.8"/>
            <rotate y="1" angle="-90"/>
            <translate x="0.99" y="1"/>
        </transform>
        <ref id="mirror"/>
    </shape>
    <!-- an aluminium box on the floor -->
    <shape type="cube" id="box">
        <transform name="to_world">
            <scale x="0.25" y="0.3" z="0.25"/>
            <rotate y="1" angle="25"/>
            <translate x="-0.35" y="0.3" z="-0.35"/>
        </transform>
        <ref id="aluminium"/>
    </shape>
    <!-- the light: 0.5 x 0.5 at y = 1.99, facing down, off centre towards the mirror -->
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale x="0.25" y="0.25"/>
            <rotate x="1" angle="90"/>
            <translate x="0.4" y="1.99" z="0.1"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0, 0, 0"/>
        </bsdf>
        <emitter type="area">
            <rgb name="radiance" value="15, 15, 15"/>
        </emitter>
    </shape>
</scene>
