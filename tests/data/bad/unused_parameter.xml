<scene version="3.0.0">
  <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
  <bsdf type="diffuse" id="white">
    <rgb name="reflectance" value="0.5"/>
    <float name="roughness" value="0.2"/>
  </bsdf>
</scene>
