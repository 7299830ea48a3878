<?xml version="1.0"?>
<!-- an absolute path to a file that is not a mesh -->
<scene version="3.0.0">
    <shape type="obj">
        <string name="filename" value="/etc/passwd"/>
    </shape>
</scene>
