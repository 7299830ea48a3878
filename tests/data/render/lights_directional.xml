<scene version="3.0.0">
    <!-- a directional emitter over tests/data/render/lights_geometry.xml (tests/render/test_lights.py) -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="2"/>
    <integrator type="path"><integer name="max_depth" value="$max_depth"/></integrator>
    <include filename="lights_geometry.xml"/>
    <emitter type="directional"><vector name="direction" x="0.4" y="-1" z="-0.5"/><rgb name="irradiance" value="1.5, 1.4, 1.2"/></emitter>
</scene>
