<!-- Environment lighting from an envmap (hashbeam's test scene for the Mitsuba importer
     and its `environment` light: see scenes/README.md, "Mitsuba 3 scenes"). The map is
     not in the repository: `scripts/mitsuba/compare.py` writes one (a sky whose colour
     changes with azimuth and height, and a small bright sun) and passes its path with
     -D envfile=PATH. The camera sees only the sphere and the floor they light: hashbeam
     looks up the pixel a direction falls in, Mitsuba interpolates bilinearly, which
     differs sub-pixel on a sky seen directly but not in the light it gives; the sky's
     azimuthal colour and the rotation make the comparison a check of the lat-long
     convention. -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="64"/>
    <default name="envfile" value="sky.exr"/>

    <integrator type="path">
        <integer name="max_depth" value="4"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 3, 2.5" target="0, 0.4, 0" up="0, 1, 0"/>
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

    <emitter type="envmap">
        <string name="filename" value="$envfile"/>
        <float name="scale" value="1.5"/>
        <transform name="to_world">
            <rotate y="1" angle="30"/>
        </transform>
    </emitter>

    <shape type="sphere">
        <point name="center" x="0" y="0.5" z="0"/>
        <float name="radius" value="0.5"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.8, 0.6, 0.4"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="10"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5"/>
        </bsdf>
    </shape>
</scene>
