<?xml version="1.0" encoding="utf-8"?>
<!-- CornellBox-Glossy by Guedis Cardenas and Morgan McGuire (Williams College, 2011), CC BY 3.0,
     https://casual-effects.com/data/ . Converted by convert.py; camera added; material mapping in README.md. -->
<scene version="3.0.0">
    <default name="width" value="512"/>
    <default name="height" value="416"/>
    <default name="spp" value="64"/>
    <default name="max_depth" value="-1"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 0.795, 3.75" target="0, 0.795, 0" up="0, 1, 0"/>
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

    <bsdf type="roughplastic" id="bsdf_sphere">
        <rgb name="diffuse_reflectance" value="0.486, 0.631, 0.663"/>
        <float name="alpha" value="0.2425"/>
        <float name="int_ior" value="1.5"/>
    </bsdf>
    <bsdf type="diffuse" id="bsdf_shortBox">
        <rgb name="reflectance" value="0.725, 0.71, 0.68"/>
    </bsdf>
    <bsdf type="roughplastic" id="bsdf_floor">
        <rgb name="diffuse_reflectance" value="0.725, 0.71, 0.68"/>
        <float name="alpha" value="0.1562"/>
        <float name="int_ior" value="1.5"/>
    </bsdf>
    <bsdf type="diffuse" id="bsdf_ceiling">
        <rgb name="reflectance" value="0.725, 0.71, 0.68"/>
    </bsdf>
    <bsdf type="diffuse" id="bsdf_backWall">
        <rgb name="reflectance" value="0.725, 0.71, 0.68"/>
    </bsdf>
    <bsdf type="diffuse" id="bsdf_leftWall">
        <rgb name="reflectance" value="0.63, 0.065, 0.05"/>
    </bsdf>
    <bsdf type="diffuse" id="bsdf_rightWall">
        <rgb name="reflectance" value="0.3725, 0.648, 0.3137"/>
    </bsdf>
    <bsdf type="diffuse" id="bsdf_light">
        <rgb name="reflectance" value="0.78, 0.78, 0.78"/>
    </bsdf>

    <shape type="obj" id="sphere">
        <string name="filename" value="meshes/sphere.obj"/>
        <ref id="bsdf_sphere"/>
    </shape>
    <shape type="obj" id="shortBox">
        <string name="filename" value="meshes/shortBox.obj"/>
        <ref id="bsdf_shortBox"/>
    </shape>
    <shape type="obj" id="floor">
        <string name="filename" value="meshes/floor.obj"/>
        <ref id="bsdf_floor"/>
    </shape>
    <shape type="obj" id="ceiling">
        <string name="filename" value="meshes/ceiling.obj"/>
        <ref id="bsdf_ceiling"/>
    </shape>
    <shape type="obj" id="backWall">
        <string name="filename" value="meshes/backWall.obj"/>
        <ref id="bsdf_backWall"/>
    </shape>
    <shape type="obj" id="rightWall">
        <string name="filename" value="meshes/rightWall.obj"/>
        <ref id="bsdf_rightWall"/>
    </shape>
    <shape type="obj" id="leftWall">
        <string name="filename" value="meshes/leftWall.obj"/>
        <ref id="bsdf_leftWall"/>
    </shape>
    <shape type="obj" id="light">
        <string name="filename" value="meshes/light.obj"/>
        <ref id="bsdf_light"/>
        <emitter type="area">
            <rgb name="radiance" value="10, 10, 10"/>
        </emitter>
    </shape>
</scene>
