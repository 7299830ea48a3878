<scene version="3.0.0">
  <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
  <shape type="serialized">
    <string name="filename" value="mesh.serialized"/>
  </shape>
</scene>
