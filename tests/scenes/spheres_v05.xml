<?xml version="1.0" encoding="utf-8"?>
<!--
    Validation scene (Mitsuba 0.5 syntax) for tests/test_mitsuba_render.py: three sphere
    lights (center/radius and toWorld forms) behind the camera, reflected by glossy plates:
    roughconductor Beckmann (default distribution, named material), roughconductor GGX
    (rgb eta/k), roughplastic GGX (named intIOR); a diffuse sphere and a diffuse floor.
    Transforms: lookat, scale/rotate (x=, axis value)/translate, matrix.
    Lights only: area emitters on spheres (jaxmis technique 'spherical' = Mitsuba's cone
    sampling). Meant for Mitsuba's `direct` integrator with a box filter.
-->
<scene version="0.5.0">
    <integrator type="direct">
        <integer name="emitterSamples" value="1"/>
        <integer name="bsdfSamples" value="1"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fovAxis" value="x"/>
        <transform name="toWorld">
            <lookat origin="0 3 6" target="0 0 0" up="0 1 0"/>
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
            <scale value="5"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.45 0.4 0.35"/>
        </bsdf>
    </shape>

    <!-- plate A: Beckmann (the default distribution), copper -->
    <shape type="rectangle" id="plateA">
        <transform name="toWorld">
            <scale x="0.7" y="0.9"/>
            <rotate x="1" angle="-22"/>
            <translate x="-1.6" y="0.9" z="0.2"/>
        </transform>
        <bsdf type="roughconductor">
            <float name="alpha" value="0.12"/>
            <string name="material" value="Cu"/>
        </bsdf>
    </shape>
    <!-- plate B: GGX, explicit eta/k, tilted with a full matrix (scale 0.7 x 0.9, rotate -25 deg about x, translate) -->
    <shape type="rectangle" id="plateB">
        <transform name="toWorld">
            <matrix value="0.7 0 0 0   0 0.815677 0.422618 0.9   0 -0.380356 0.906308 0.2   0 0 0 1"/>
        </transform>
        <bsdf type="roughconductor">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.2"/>
            <rgb name="eta" value="0.2, 0.92, 1.1"/>
            <rgb name="k" value="3.9, 2.45, 2.14"/>
        </bsdf>
    </shape>
    <!-- plate C: rough plastic (GGX), rotated about an arbitrary axis -->
    <shape type="rectangle" id="plateC">
        <transform name="toWorld">
            <scale x="0.7" y="0.9"/>
            <rotate x="1" angle="-28"/>
            <rotate value="0 1 0" angle="-15"/>
            <translate x="1.6" y="0.9" z="0.2"/>
        </transform>
        <bsdf type="roughplastic">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.1"/>
            <string name="intIOR" value="bk7"/>
            <rgb name="diffuseReflectance" value="0.15 0.3 0.6"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="ball">
        <point name="center" x="0.3" y="0.3" z="1.9"/>
        <float name="radius" value="0.35"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7 0.7 0.7"/>
        </bsdf>
    </shape>

    <!-- lights: behind and above the camera -->
    <shape type="sphere" id="light_small">
        <point name="center" x="-2" y="4.5" z="8.5"/>
        <float name="radius" value="0.25"/>
        <emitter type="area">
            <rgb name="radiance" value="60 45 30"/>
        </emitter>
    </shape>
    <shape type="sphere" id="light_medium">
        <transform name="toWorld">
            <scale value="0.5"/>
            <translate x="0.3" y="5" z="9"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="10 12 15"/>
        </emitter>
    </shape>
    <shape type="sphere" id="light_large">
        <point name="center" x="2.5" y="4" z="8"/>
        <float name="radius" value="0.8"/>
        <emitter type="area">
            <spectrum name="radiance" value="3"/>
        </emitter>
    </shape>
</scene>
