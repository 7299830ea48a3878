<?xml version="1.0" encoding="utf-8"?>
<!-- A small Cornell-like box with glossy (GGX/Beckmann conductors, GGX rough plastic), mirror, glass and plastic materials for the render tests (radiosity-cl and Mitsuba 3 read this same file).
     Walls are rectangles ([-1,1]^2, normal +z, transformed); two cubes lifted 0.01 off the floor (a
     glass cube's bottom coplanar with the floor would make the result depend on tie-breaking); one light.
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
    <bsdf type="plastic" id="plastic_floor">
        <rgb name="diffuse_reflectance" value="0.5, 0.45, 0.4"/>
        <float name="int_ior" value="1.5"/>
    </bsdf>
    <bsdf type="roughconductor" id="gold">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.2"/>
        <rgb name="eta" value="0.2, 0.9, 1.1"/>
        <rgb name="k" value="3.9, 2.4, 2.2"/>
    </bsdf>
    <bsdf type="roughconductor" id="brushed">
        <string name="distribution" value="beckmann"/>
        <float name="alpha" value="0.35"/>
    </bsdf>
    <bsdf type="dielectric" id="glass">
        <float name="int_ior" value="1.5"/>
        <float name="ext_ior" value="1.0"/>
    </bsdf>
    <bsdf type="conductor" id="mirror"/>
    <bsdf type="roughplastic" id="red_plastic">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.25"/>
        <rgb name="diffuse_reflectance" value="0.63, 0.065, 0.05"/>
    </bsdf>
    <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.63, 0.065, 0.05"/></bsdf>
    <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.14, 0.45, 0.091"/></bsdf>
    <bsdf type="diffuse" id="lightmat"><rgb name="reflectance" value="0.78, 0.78, 0.78"/></bsdf>

    <!-- floor y = -1, normal +y -->
    <shape type="rectangle" id="floor">
        <transform name="to_world"><rotate x="1" angle="-90"/><translate y="-1"/></transform>
        <ref id="plastic_floor"/>
    </shape>
    <!-- ceiling y = 1, normal -y -->
    <shape type="rectangle" id="ceiling">
        <transform name="to_world"><rotate x="1" angle="90"/><translate y="1"/></transform>
        <ref id="white"/>
    </shape>
    <!-- back wall z = 1, normal -z -->
    <shape type="rectangle" id="back">
        <transform name="to_world"><rotate y="1" angle="180"/><translate z="1"/></transform>
        <ref id="brushed"/>
    </shape>
    <!-- x = 1 (image left), normal -x -->
    <shape type="rectangle" id="red_wall">
        <transform name="to_world"><rotate y="1" angle="-90"/><translate x="1"/></transform>
        <ref id="red_plastic"/>
    </shape>
    <!-- x = -1 (image right), normal +x -->
    <shape type="rectangle" id="green_wall">
        <transform name="to_world"><rotate y="1" angle="90"/><translate x="-1"/></transform>
        <ref id="green"/>
    </shape>
    <shape type="cube" id="tall_box">
        <transform name="to_world">
            <scale x="0.3" y="0.6" z="0.3"/><rotate y="1" angle="20"/><translate x="0.35" y="-0.39" z="0.3"/>
        </transform>
        <ref id="gold"/>
    </shape>
    <shape type="cube" id="short_box">
        <transform name="to_world">
            <scale value="0.3"/><rotate y="1" angle="-17"/><translate x="-0.35" y="-0.69" z="-0.25"/>
        </transform>
        <ref id="glass"/>
    </shape>
    <!-- a small mirror on the x = -1 wall -->
    <shape type="rectangle" id="mirror_panel">
        <transform name="to_world"><scale value="0.3"/><rotate y="1" angle="90"/><translate x="-0.99" y="0.2" z="0.3"/></transform>
        <ref id="mirror"/>
    </shape>
    <!-- light just below the ceiling, normal -y -->
    <shape type="rectangle" id="light">
        <transform name="to_world"><scale value="0.25"/><rotate x="1" angle="90"/><translate y="0.995"/></transform>
        <ref id="lightmat"/>
        <emitter type="area"><rgb name="radiance" value="17, 12, 4"/></emitter>
    </shape>
</scene>
