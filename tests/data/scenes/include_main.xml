<scene version="3.0.0">
    <default name="albedo" value="0.5"/>
    <include filename="parts/materials.xml"/>
    <shape type="rectangle" id="light">
        <ref id="wall"/>
        <emitter type="area"><rgb name="radiance" value="2, 3, 4"/></emitter>
    </shape>
</scene>
