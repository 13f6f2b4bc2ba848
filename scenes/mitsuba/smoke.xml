<!-- A heterogeneous medium from a Mitsuba .vol grid (hashbeam's test scene for the
     Mitsuba importer: see scenes/README.md, "Mitsuba 3 scenes"). The grid file is not
     in the repository: `scripts/mitsuba/compare.py` and tests/mitsuba_import.rs write
     it and pass its path with -D volfile=PATH. -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="64"/>
    <default name="max_depth" value="8"/>
    <default name="volfile" value="smoke.vol"/>

    <integrator type="volpath">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="y"/>
        <transform name="to_world">
            <lookat origin="1, 1.5, 4.5" target="0, -0.2, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="tent"/>
        </film>
    </sensor>

    <shape type="cube">
        <transform name="to_world">
            <translate value="0, 0.1, 0"/>
        </transform>
        <bsdf type="null"/>
        <medium type="heterogeneous" name="interior">
            <volume type="gridvolume" name="sigma_t">
                <string name="filename" value="$volfile"/>
                <transform name="to_world">
                    <scale value="2"/>
                    <translate value="-1, -0.9, -1"/>
                </transform>
            </volume>
            <rgb name="albedo" value="0.95, 0.9, 0.8"/>
            <float name="scale" value="4"/>
            <phase type="isotropic"/>
        </medium>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <rotate x="1" angle="-90"/>
            <translate y="-1"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.5, 0.55, 0.6"/>
            </bsdf>
        </bsdf>
    </shape>

    <emitter type="spot">
        <transform name="to_world">
            <lookat origin="-2, 3, 2" target="0, 0, 0"/>
        </transform>
        <rgb name="intensity" value="40, 36, 30"/>
        <float name="cutoff_angle" value="40"/>
        <float name="beam_width" value="39"/>
    </emitter>

    <emitter type="directional">
        <vector name="direction" x="0.3" y="-1" z="-0.4"/>
        <rgb name="irradiance" value="0.8, 0.8, 1.0"/>
    </emitter>
</scene>
