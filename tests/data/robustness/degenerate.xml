<scene version="3.0.0">
    <!-- tests/robustness/test_degenerate_and_nan.py: 3 degenerate triangles dropped, 2 slivers kept -->
    <sensor type="perspective">
        <float name="fov" value="70"/>
        <transform name="to_world">
            <lookat origin="0, 3, 0.3" target="0, 0, 0.3" up="0, 0, 1"/>
        </transform>
        <film type="hdrfilm">
            <integer name="width" value="8"/>
            <integer name="height" value="8"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.7, 0.7, 0.7"/>
    </bsdf>
    <shape type="obj" id="junk">
        <string name="filename" value="degenerate.obj"/>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale value="0.3"/>
            <rotate x="1" angle="90"/>
            <translate y="2"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="5, 5, 5"/>
        </emitter>
    </shape>
</scene>
