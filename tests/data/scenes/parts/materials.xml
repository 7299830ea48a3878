<scene version="3.0.0">
    <!-- included by include_main.xml: file names here resolve relative to this file -->
    <default name="albedo" value="0.25"/>
    <bsdf type="diffuse" id="wall">
        <rgb name="reflectance" value="$albedo"/>
    </bsdf>
    <shape type="obj" id="part_mesh">
        <string name="filename" value="part.obj"/>
        <ref id="wall"/>
    </shape>
</scene>
