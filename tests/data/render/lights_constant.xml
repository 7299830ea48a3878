<scene version="3.0.0">
    <!-- a constant emitter over tests/data/render/lights_geometry.xml (tests/render/test_lights.py) -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="2"/>
    <integrator type="path"><integer name="max_depth" value="$max_depth"/></integrator>
    <include filename="lights_geometry.xml"/>
    <emitter type="constant"><rgb name="radiance" value="0.5, 0.6, 0.8"/></emitter>
</scene>
