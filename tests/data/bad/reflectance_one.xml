<scene version="3.0.0">
  <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
  <shape type="cube">
    <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 1.0, 0.5"/></bsdf>
  </shape>
</scene>
