<scene version="3.0.0">
    <!-- shared by lights_*.xml: an open corner (floor, back wall), a box and a glossy sphere -->
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world"><lookat origin="0, 2.2, 4.2" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="48"/><integer name="height" value="36"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="grey"><rgb name="reflectance" value="0.6, 0.55, 0.5"/></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="2"/></transform>
        <ref id="grey"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="2"/><translate y="2" z="-2"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.3, 0.5, 0.7"/></bsdf>
    </shape>
    <shape type="cube">
        <transform name="to_world"><scale value="0.35"/><rotate y="1" angle="30"/><translate x="-0.6" y="0.35" z="-0.3"/></transform>
        <ref id="grey"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.7" y="0.45" z="0.2"/><float name="radius" value="0.45"/>
        <bsdf type="roughplastic"><float name="alpha" value="0.2"/><rgb name="diffuse_reflectance" value="0.7, 0.3, 0.2"/></bsdf>
    </shape>
</scene>
