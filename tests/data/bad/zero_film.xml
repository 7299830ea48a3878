<scene version="3.0.0">
  <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
  <sensor type="perspective">
    <film type="hdrfilm">
      <integer name="width" value="0"/>
      <integer name="height" value="32"/>
    </film>
  </sensor>
</scene>
