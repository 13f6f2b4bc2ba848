<!-- A cube of homogeneous fog (hashbeam's test scene for the Mitsuba importer: see
     scenes/README.md, "Mitsuba 3 scenes"): lit by a rectangle area light and a point
     light, over a diffuse floor. -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="64"/>
    <default name="max_depth" value="8"/>

    <integrator type="volpath">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="45"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 1, 5" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <medium type="homogeneous" id="fog">
        <rgb name="albedo" value="0.9, 0.8, 0.6"/>
        <float name="sigma_t" value="1.5"/>
        <float name="scale" value="1"/>
        <phase type="hg">
            <float name="g" value="0.3"/>
        </phase>
    </medium>

    <shape type="cube">
        <transform name="to_world">
            <scale value="0.8"/>
            <rotate y="1" angle="30"/>
        </transform>
        <bsdf type="null"/>
        <ref name="interior" id="fog"/>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <rotate x="1" angle="-90"/>
            <translate y="-1"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.6, 0.6, 0.6"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="0.6"/>
            <rotate x="1" angle="90"/>
            <translate y="2.5"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="8, 8, 8"/>
        </emitter>
    </shape>

    <emitter type="point">
        <point name="position" x="2" y="1.5" z="2"/>
        <rgb name="intensity" value="6, 5, 4"/>
    </emitter>
</scene>
