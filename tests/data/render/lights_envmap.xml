<scene version="3.0.0">
    <!-- a envmap emitter over tests/data/render/lights_geometry.xml (tests/render/test_lights.py) -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="2"/>
    <integrator type="path"><integer name="max_depth" value="$max_depth"/></integrator>
    <include filename="lights_geometry.xml"/>
    <emitter type="envmap"><string name="filename" value="sky_small.exr"/><float name="scale" value="0.8"/><transform name="to_world"><rotate y="1" angle="40"/></transform></emitter>
</scene>
