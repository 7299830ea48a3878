<?xml version="1.0"?>
<!-- a mesh in the parent folder, reached with '..' -->
<scene version="3.0.0">
    <shape type="obj">
        <string name="filename" value="../floor.obj"/>
    </shape>
    <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1, 1, 1"/></emitter></shape>
</scene>
