<scene version="3.0.0">
    <!-- 24 small area lights facing down (seen from behind only), two spots and a point light: the light tree
         (tests/render/test_lights.py) -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="2"/>
    <integrator type="path"><integer name="max_depth" value="$max_depth"/></integrator>
    <include filename="lights_geometry.xml"/>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-1.800" y="1.638" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="31.916, 30.485, 22.025"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-1.286" y="1.410" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="31.207, 24.998, 28.975"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-0.771" y="1.758" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="19.038, 16.384, 13.543"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-0.257" y="1.378" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="18.352, 16.534, 15.075"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="0.257" y="1.897" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="28.780, 26.605, 28.653"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="0.771" y="1.351" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="9.806, 9.046, 6.056"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="1.286" y="1.225" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="20.447, 18.264, 19.769"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="1.800" y="1.640" z="-1.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="20.424, 18.368, 14.276"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-1.800" y="1.208" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="10.772, 10.109, 7.328"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-1.286" y="1.459" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="5.112, 4.938, 3.383"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-0.771" y="1.387" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="31.410, 28.330, 29.490"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-0.257" y="1.648" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="27.253, 22.301, 22.251"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="0.257" y="1.555" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="31.140, 27.162, 26.135"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="0.771" y="1.241" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="16.629, 14.378, 10.976"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="1.286" y="1.771" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="16.383, 16.314, 13.696"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="1.800" y="1.624" z="-0.800"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="24.140, 22.578, 15.940"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-1.800" y="1.508" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="12.187, 10.731, 7.784"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-1.286" y="1.877" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="11.450, 10.698, 8.246"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-0.771" y="1.812" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="24.866, 20.548, 23.325"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="-0.257" y="1.861" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="32.118, 29.354, 21.139"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="0.257" y="1.335" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="32.837, 29.897, 22.074"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="0.771" y="1.819" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="24.247, 22.160, 18.198"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="1.286" y="1.488" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="12.185, 9.840, 11.581"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale value="0.04"/><translate x="1.800" y="1.527" z="0.200"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="21.429, 18.524, 19.298"/></emitter>
    </shape>
    <emitter type="spot">
        <transform name="to_world"><lookat origin="-1.2, 2.0, 1.0" target="-0.6, 0, -0.3" up="0, 1, 0"/></transform>
        <rgb name="intensity" value="4"/><float name="cutoff_angle" value="20"/>
    </emitter>
    <emitter type="spot">
        <transform name="to_world"><lookat origin="1.2, 2.0, 1.2" target="0.7, 0.4, 0.2" up="0, 1, 0"/></transform>
        <rgb name="intensity" value="3, 2, 1"/><float name="cutoff_angle" value="15"/><float name="beam_width" value="5"/>
    </emitter>
    <emitter type="point"><point name="position" x="0" y="1.9" z="1.5"/><rgb name="intensity" value="0.5"/></emitter>
</scene>
