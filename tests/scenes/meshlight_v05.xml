<?xml version="1.0" encoding="utf-8"?>
<!--
    Validation scene (Mitsuba 0.5 syntax) for tests/test_mitsuba_render.py: an OBJ mesh
    emitter (pyramid.obj upside down; one-sided triangles, its base faces up and lights
    nothing) and a tilted rectangle light over a twosided diffuse floor; a roughconductor
    GGX cube (silver), a roughplastic Beckmann panel (specularReflectance) and a diffuse
    cube. Transforms: lookat, matrix, rotate about x=/y=/axis, scale (value, x= y= z=).
    Lights: triangles and a rectangle (jaxmis technique 'area' = Mitsuba's uniform
    position sampling; Mitsuba picks a mesh triangle by area, jaxmis by uniform light
    selection: same expectation, different noise). For Mitsuba's `direct` integrator.
-->
<scene version="0.5.0">
    <integrator type="direct">
        <integer name="emitterSamples" value="1"/>
        <integer name="bsdfSamples" value="1"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="32"/>
        <string name="fovAxis" value="y"/>
        <transform name="toWorld">
            <lookat origin="2.2 2.4 4.2" target="0 0.2 0.2" up="0 1 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sampleCount" value="64"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="32"/>
            <integer name="height" value="24"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="rectangle" id="floor">
        <transform name="toWorld">
            <scale value="4"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.5 0.5 0.45"/>
            </bsdf>
        </bsdf>
    </shape>

    <!-- the mesh light: apex down, its tip 1.95 above the floor, just above the view -->
    <shape type="obj" id="lamp">
        <string name="filename" value="pyramid.obj"/>
        <boolean name="faceNormals" value="true"/>
        <transform name="toWorld">
            <scale x="0.3" y="0.25" z="0.3"/>
            <rotate z="1" angle="180"/>
            <rotate y="1" angle="30"/>
            <translate x="-0.6" y="2.2" z="0.3"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="6 5 3.5"/>
        </emitter>
    </shape>
    <!-- a 0.8 x 0.5 rectangle light at the back, tilted 45 degrees down towards the scene -->
    <shape type="rectangle" id="panel_light">
        <transform name="toWorld">
            <scale x="0.4" y="0.25"/>
            <rotate x="1" angle="45"/>
            <translate x="0.6" y="1.6" z="-1.6"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="4 5 7"/>
        </emitter>
    </shape>

    <shape type="cube" id="metal">
        <transform name="toWorld">
            <matrix value="0.3 0 0 0.45   0 0.3 0 0.3   0 0 0.3 -0.2   0 0 0 1"/>
            <rotate value="0 1 0" angle="35"/>
        </transform>
        <bsdf type="roughconductor">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.3"/>
            <string name="material" value="Ag"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="glossy_panel">
        <transform name="toWorld">
            <scale x="0.5" y="0.4"/>
            <translate y="0.4"/>
            <rotate y="1" angle="-50"/>
            <translate x="-0.9" z="-0.6"/>
        </transform>
        <bsdf type="roughplastic">
            <float name="alpha" value="0.2"/>
            <string name="intIOR" value="acrylic glass"/>
            <rgb name="diffuseReflectance" value="0.6 0.2 0.15"/>
            <rgb name="specularReflectance" value="0.8 0.8 0.8"/>
        </bsdf>
    </shape>
    <shape type="cube" id="block">
        <transform name="toWorld">
            <scale x="0.2" y="0.15" z="0.35"/>
            <translate x="0.2" y="0.15" z="0.9"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.3 0.55 0.3"/>
        </bsdf>
    </shape>
</scene>
