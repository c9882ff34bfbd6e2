<!-- Gallery of the shipped neural BTF materials (scenes/materials/, trained by
     `neubtf train`, see docs/training.md): four spheres side by side on a ground
     plane, lit by a constant environment and a sun, as in scenes/preview.xml.
     Render:  neubtf render scenes/gallery.xml -o gallery
     Swap one:  neubtf render scenes/gallery.xml -D m1=materials/bumps.npz -->
<scene version="3.0.0">
    <default name="m1" value="materials/bricks.npz"/>
    <default name="m2" value="materials/leather.npz"/>
    <default name="m3" value="materials/weave.npz"/>
    <default name="m4" value="materials/grooves.npz"/>
    <default name="spp" value="32"/>
    <default name="width" value="640"/>
    <default name="height" value="220"/>
    <default name="tiles" value="2"/>

    <integrator type="neubtf_path">
        <integer name="max_depth" value="4"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 2.2, 8.8" target="0, 0.8, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <bsdf type="neubtf" id="mat1">
        <string name="weights" value="$m1"/>
        <transform name="to_uv"><scale x="$tiles" y="$tiles"/></transform>
    </bsdf>
    <bsdf type="neubtf" id="mat2">
        <string name="weights" value="$m2"/>
        <transform name="to_uv"><scale x="$tiles" y="$tiles"/></transform>
    </bsdf>
    <bsdf type="neubtf" id="mat3">
        <string name="weights" value="$m3"/>
        <transform name="to_uv"><scale x="$tiles" y="$tiles"/></transform>
    </bsdf>
    <bsdf type="neubtf" id="mat4">
        <string name="weights" value="$m4"/>
        <transform name="to_uv"><scale x="$tiles" y="$tiles"/></transform>
    </bsdf>

    <!-- spheres of radius 0.85 resting on the ground, 2 units apart -->
    <shape type="sphere">
        <point name="center" x="-3" y="0.85" z="0"/>
        <float name="radius" value="0.85"/>
        <ref id="mat1"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="-1" y="0.85" z="0"/>
        <float name="radius" value="0.85"/>
        <ref id="mat2"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="1" y="0.85" z="0"/>
        <float name="radius" value="0.85"/>
        <ref id="mat3"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="3" y="0.85" z="0"/>
        <float name="radius" value="0.85"/>
        <ref id="mat4"/>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="10"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.4, 0.4, 0.4"/>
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
