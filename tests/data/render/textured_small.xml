<?xml version="1.0" encoding="utf-8"?>
<!-- The small box with a bitmap-textured floor and back wall (uv and sRGB conventions) for the render tests (radiosity-cl and Mitsuba 3 read this same file).
     Walls are rectangles ([-1,1]^2, normal +z, transformed); two cubes; one ceiling light.
     Camera convention: Mitsuba's (+x of the world appears on the image's left here). -->
<scene version="3.0.0">
    <default name="width" value="40"/>
    <default name="height" value="40"/>
    <default name="spp" value="64"/>
    <default name="max_depth" value="-1"/>
    <default name="rfilter" value="box"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="39.3077"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 0, -3.4" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <rfilter type="$rfilter"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.73, 0.73, 0.73"/></bsdf>
    <bsdf type="diffuse" id="textured">
        <texture type="bitmap" name="reflectance">
            <string name="filename" value="checker.png"/>
        </texture>
    </bsdf>
    <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.63, 0.065, 0.05"/></bsdf>
    <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.14, 0.45, 0.091"/></bsdf>
    <bsdf type="diffuse" id="lightmat"><rgb name="reflectance" value="0.78, 0.78, 0.78"/></bsdf>

    <!-- floor y = -1, normal +y -->
    <shape type="rectangle" id="floor">
        <transform name="to_world"><rotate x="1" angle="-90"/><translate y="-1"/></transform>
        <ref id="textured"/>
    </shape>
    <!-- ceiling y = 1, normal -y -->
    <shape type="rectangle" id="ceiling">
        <transform name="to_world"><rotate x="1" angle="90"/><translate y="1"/></transform>
        <ref id="white"/>
    </shape>
    <!-- back wall z = 1, normal -z -->
    <shape type="rectangle" id="back">
        <transform name="to_world"><rotate y="1" angle="180"/><translate z="1"/></transform>
        <ref id="textured"/>
    </shape>
    <!-- x = 1 (image left), normal -x -->
    <shape type="rectangle" id="red_wall">
        <transform name="to_world"><rotate y="1" angle="-90"/><translate x="1"/></transform>
        <ref id="red"/>
    </shape>
    <!-- x = -1 (image right), normal +x -->
    <shape type="rectangle" id="green_wall">
        <transform name="to_world"><rotate y="1" angle="90"/><translate x="-1"/></transform>
        <ref id="green"/>
    </shape>
    <shape type="cube" id="tall_box">
        <transform name="to_world">
            <scale x="0.3" y="0.6" z="0.3"/><rotate y="1" angle="20"/><translate x="0.35" y="-0.4" z="0.3"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="cube" id="short_box">
        <transform name="to_world">
            <scale value="0.3"/><rotate y="1" angle="-17"/><translate x="-0.35" y="-0.7" z="-0.25"/>
        </transform>
        <ref id="white"/>
    </shape>
    <!-- light just below the ceiling, normal -y -->
    <shape type="rectangle" id="light">
        <transform name="to_world"><scale value="0.25"/><rotate x="1" angle="90"/><translate y="0.995"/></transform>
        <ref id="lightmat"/>
        <emitter type="area"><rgb name="radiance" value="17, 12, 4"/></emitter>
    </shape>
</scene>
