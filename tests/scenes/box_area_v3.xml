<?xml version="1.0" encoding="utf-8"?>
<!--
    Validation scene (Mitsuba 3 syntax) for tests/test_mitsuba_render.py: box_v3.xml without
    its point light (the renderer has area lights only) and with a 32x24 film. Shared BSDFs
    from box_materials.xml (<include>, <ref>): twosided diffuse, diffuse, roughplastic with
    Mitsuba's default (Beckmann) distribution; an OBJ mesh (pyramid.obj, face normals) with
    an isotropic GGX gold conductor; a cube, a disk, and a rectangle light (flip_normals).
    Transforms: matrix, lookat, translate/rotate (axis value and y=)/scale (value, x= y=).
    Lights: one rectangle (jaxmis technique 'area' = Mitsuba's uniform position sampling).
-->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="light_radiance" value="12 11 9"/>

    <integrator type="direct">
        <integer name="emitter_samples" value="1"/>
        <integer name="bsdf_samples" value="1"/>
    </integrator>

    <include filename="box_materials.xml"/>

    <sensor type="perspective">
        <float name="fov" value="42"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0 1 3.8" target="0 0.9 0" up="0 1 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="32"/>
            <integer name="height" value="24"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <!-- floor: y = 0, normal +y, as a full 4x4 matrix (row major) -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <matrix value="1 0 0 0   0 0 1 0   0 -1 0 0   0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <translate value="0 1 -1"/>
        </transform>
        <ref name="bsdf" id="white"/>
    </shape>
    <shape type="rectangle" id="left">
        <transform name="to_world">
            <rotate value="0 1 0" angle="90"/>
            <translate x="-1" y="1"/>
        </transform>
        <ref id="red"/>
    </shape>
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale x="0.3" y="0.25"/>
            <rotate x="1" angle="-90"/>
            <translate x="0.1" y="1.98" z="-0.1"/>
        </transform>
        <!-- rotate x -90 turns the normal to +y; flipped, the light faces down -->
        <boolean name="flip_normals" value="true"/>
        <emitter type="area">
            <rgb name="radiance" value="$light_radiance"/>
        </emitter>
    </shape>

    <shape type="obj" id="gem">
        <string name="filename" value="pyramid.obj"/>
        <boolean name="face_normals" value="true"/>
        <transform name="to_world">
            <scale value="0.35"/>
            <rotate y="1" angle="25"/>
            <translate x="-0.35" y="0.0" z="0.1"/>
        </transform>
        <bsdf type="roughconductor">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.2"/>
            <string name="material" value="Au"/>
        </bsdf>
    </shape>
    <shape type="cube" id="block">
        <transform name="to_world">
            <scale value="0.2 0.3 0.2"/>
            <rotate value="0 1 0" angle="-20"/>
            <translate value="0.45 0.3 -0.2"/>
        </transform>
        <ref id="plastic"/>
    </shape>
    <shape type="disk" id="coaster">
        <transform name="to_world">
            <scale value="0.25"/>
            <rotate value="1 0 0" angle="-90"/>
            <translate value="-0.35 0.001 0.1"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.2 0.5 0.2"/>
        </bsdf>
    </shape>
</scene>
