<?xml version="1.0"?>
<scene version="3.0.0">
    <shape type="rectangle">
        <bsdf type="diffuse">
            <texture type="bitmap" name="reflectance">
                <string name="filename" value="bomb.png"/>
            </texture>
        </bsdf>
    </shape>
</scene>
