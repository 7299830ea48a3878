<scene version="3.0.0">
    <!-- included by include_main.xml: file names resolve against the main scene folder, as in Mitsuba -->
    <default name="albedo" value="0.25"/>
    <bsdf type="diffuse" id="wall">
        <rgb name="reflectance" value="$albedo"/>
    </bsdf>
    <shape type="obj" id="part_mesh">
        <string name="filename" value="parts/part.obj"/>
        <ref id="wall"/>
    </shape>
</scene>
