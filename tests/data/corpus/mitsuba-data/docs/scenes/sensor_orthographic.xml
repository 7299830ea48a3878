<scene version="3.0.0">
	<sensor type="orthographic" id="Camera-camera">
		<transform name="to_world">
			<scale x="2" y="2"/>
			<lookat target="3.04072, -2.85176, 2.80939" origin="3.69558, -3.46243, 3.25463" up="-0.317366, 0.312466, 0.895346"/>
		</transform>

		<sampler type="independent">
			<integer name="sample_count" value="$spp"/>
		</sampler>

		<film type="hdrfilm" id="film">
			<integer name="width" value="960"/>
			<integer name="height" value="720"/>
			<string name="pixel_format" value="rgb"/>
			<rfilter type="gaussian"/>
		</film>
	</sensor>

    <include filename="include/sensor_scene.xml"/>
</scene>