<?xml version="1.0"?>
<scene version="3.0.0">
    <shape type="ply">
        <string name="filename" value="long_face_list.ply"/>
    </shape>
</scene>
