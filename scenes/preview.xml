<!-- Preview scene of a neural BTF material: a sphere on a ground plane, lit by a
     constant environment and a sharp sun (directional light).
     Render:  neubtf render scenes/preview.xml -o preview
     Swap the material:  neubtf render scenes/preview.xml -D material=materials/bricks.npz -->
<scene version="3.0.0">
    <default name="material" value="materials/bumps.npz"/>
    <default name="spp" value="64"/>
    <default name="res" value="384"/>
    <default name="tiles" value="3"/>

    <integrator type="neubtf_path">
        <integer name="max_depth" value="4"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="32"/>
        <transform name="to_world">
            <lookat origin="0, 2.2, 4.4" target="0, 0.55, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <bsdf type="neubtf" id="btf">
        <string name="weights" value="$material"/>
        <transform name="to_uv">
            <scale x="$tiles" y="$tiles"/>
        </transform>
    </bsdf>

    <bsdf type="diffuse" id="floor">
        <rgb name="reflectance" value="0.45, 0.45, 0.45"/>
    </bsdf>

    <!-- the curved object: a sphere of radius 1 resting on the ground -->
    <shape type="sphere">
        <point name="center" x="0" y="1" z="0"/>
        <float name="radius" value="1"/>
        <ref id="btf"/>
    </shape>

    <!-- the ground plane, also in the neural material, tiled 8 × 8 -->
    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="6"/>
        </transform>
        <bsdf type="neubtf">
            <string name="weights" value="$material"/>
            <transform name="to_uv">
                <scale x="8" y="8"/>
            </transform>
        </bsdf>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.25, 0.28, 0.33"/>
    </emitter>

    <emitter type="directional">
        <vector name="direction" x="-0.45" y="-0.75" z="-0.5"/>
        <rgb name="irradiance" value="2.6, 2.45, 2.2"/>
    </emitter>
</scene>
