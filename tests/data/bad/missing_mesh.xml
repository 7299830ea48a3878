<scene version="3.0.0">
  <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
  <shape type="obj">
    <string name="filename" value="does_not_exist.obj"/>
  </shape>
</scene>
