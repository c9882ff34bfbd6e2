<!-- A far, grazing, tiled plane: the case level of detail is for. The camera is
     0.35 above a 60 x 60 ground tiled 160 x 160 times, looking towards the
     horizon, so a pixel covers from under one texel (bottom rows) to hundreds
     of texels (top rows), and strongly anisotropically. Lit by a sun only, so that
     what noise there is comes from the texture within a pixel: aliasing.
     Render:  neubtf render scenes/far_plane.xml -o far_plane
     Benchmark (constant lod vs. footprint lod vs. truth):  python benchmarks/bench_lod.py -->
<scene version="3.0.0">
    <default name="material" value="materials/weave.npz"/>
    <default name="integrator" value="neubtf_path"/>
    <default name="lod_mode" value="footprint"/>
    <default name="lod" value="0"/>
    <default name="lod_axis" value="mean"/>
    <default name="cone_scale" value="1"/>
    <default name="spp" value="16"/>
    <default name="width" value="160"/>
    <default name="height" value="96"/>
    <default name="tiles" value="160"/>

    <integrator type="$integrator">
        <integer name="max_depth" value="2"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world">
            <lookat origin="0, 0.35, 0" target="0, 0.18, -1" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="30"/>
        </transform>
        <bsdf type="neubtf">
            <string name="weights" value="$material"/>
            <string name="lod_mode" value="$lod_mode"/>
            <float name="lod" value="$lod"/>
            <string name="lod_axis" value="$lod_axis"/>
            <transform name="to_uv">
                <scale x="$tiles" y="$tiles"/>
            </transform>
        </bsdf>
    </shape>

    <emitter type="directional">
        <vector name="direction" x="-0.3" y="-0.6" z="-0.7"/>
        <rgb name="irradiance" value="2.6, 2.45, 2.2"/>
    </emitter>
</scene>
