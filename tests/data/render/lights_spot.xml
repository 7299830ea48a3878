<scene version="3.0.0">
    <!-- a spot emitter over tests/data/render/lights_geometry.xml (tests/render/test_lights.py) -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="2"/>
    <integrator type="path"><integer name="max_depth" value="$max_depth"/></integrator>
    <include filename="lights_geometry.xml"/>
    <emitter type="spot"><transform name="to_world"><lookat origin="-0.5, 2.5, 1.5" target="0.2, 0, -0.2" up="0, 1, 0"/></transform><rgb name="intensity" value="8"/><float name="cutoff_angle" value="25"/><float name="beam_width" value="12"/></emitter>
</scene>
