<scene version="3.0.0">
    <!-- a point emitter over tests/data/render/lights_geometry.xml (tests/render/test_lights.py) -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="2"/>
    <integrator type="path"><integer name="max_depth" value="$max_depth"/></integrator>
    <include filename="lights_geometry.xml"/>
    <emitter type="point"><point name="position" x="0.3" y="1.6" z="0.8"/><rgb name="intensity" value="2, 1.8, 1.5"/></emitter>
</scene>
