<scene version="3.0.0">
    <path value="../../common"/>

	<bsdf type="diffuse" id="object_bsdf">
        <rgb name="reflectance" value="0.2, 0.25, 0.7"/>
    </bsdf>

    <shape type="cylinder">
        <float name="radius" value="0.5"/>
		<transform name="to_world">
			<rotate z="1" angle="225"/>
			<translate x="0" y="0" z="0.2"/>
		</transform>
        <ref id="object_bsdf"/>
    </shape>

    <include filename="include/shape_scene.xml"/>
</scene>
