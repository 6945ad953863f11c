<?xml version="1.0" encoding="utf-8"?>
<!--
    Veach-style MIS test scene in Mitsuba 0.5 syntax (camelCase names, <rotate x=...>,
    <point x= y= z=>). Four glossy plates (roughconductor, Beckmann) lit by four sphere
    lights of different sizes; a diffuse floor and a rough-plastic back wall.
    Meant for Mitsuba's `direct` integrator with a box filter.
-->
<scene version="0.5.0">
    <default name="spp" value="16"/>
    <default name="width" value="48"/>

    <integrator type="direct">
        <integer name="emitterSamples" value="1"/>
        <integer name="bsdfSamples" value="1"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="38"/>
        <string name="fovAxis" value="smaller"/>
        <transform name="toWorld">
            <lookat origin="0 2.5 15" target="0 -1.5 2.5" up="0 1 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sampleCount" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="32"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <!-- plates: scale (per axis), then rotate about x, then translate -->
    <shape type="rectangle" id="plate1">
        <transform name="toWorld">
            <scale x="4" y="0.45"/>
            <rotate x="1" angle="-72"/>
            <translate y="-2.7" z="6.2"/>
        </transform>
        <bsdf type="roughconductor">
            <float name="alpha" value="0.005"/>
            <string name="material" value="Cu"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="plate2">
        <transform name="toWorld">
            <scale x="4" y="0.45"/>
            <rotate x="1" angle="-60"/>
            <translate y="-2.0" z="5.0"/>
        </transform>
        <bsdf type="roughconductor">
            <float name="alpha" value="0.02"/>
            <string name="distribution" value="beckmann"/>
            <rgb name="eta" value="0.2, 0.92, 1.1"/>
            <rgb name="k" value="3.9, 2.45, 2.14"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="plate3">
        <transform name="toWorld">
            <scale x="4" y="0.45"/>
            <rotate x="1" angle="-48"/>
            <translate y="-1.1" z="3.9"/>
        </transform>
        <bsdf type="roughconductor">
            <float name="alpha" value="0.05"/>
            <spectrum name="eta" value="1.5"/>
            <spectrum name="k" value="3"/>
            <rgb name="specularReflectance" value="0.9 0.9 0.8"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="plate4">
        <transform name="toWorld">
            <scale x="4" y="0.45"/>
            <rotate x="1" angle="-36"/>
            <translate y="0" z="3.0"/>
        </transform>
        <bsdf type="roughconductor">
            <float name="alpha" value="0.12"/>
            <string name="material" value="Al"/>
        </bsdf>
    </shape>

    <!-- sphere lights: center/radius, and one given by its toWorld -->
    <shape type="sphere" id="light1">
        <point name="center" x="-3.75" y="0" z="0"/>
        <float name="radius" value="0.03"/>
        <emitter type="area">
            <spectrum name="radiance" value="800"/>
        </emitter>
    </shape>
    <shape type="sphere" id="light2">
        <point name="center" x="-1.25" y="0" z="0"/>
        <float name="radius" value="0.1"/>
        <emitter type="area">
            <rgb name="radiance" value="100 80 60"/>
        </emitter>
    </shape>
    <shape type="sphere" id="light3">
        <point name="center" x="1.25" y="0" z="0"/>
        <float name="radius" value="0.3"/>
        <emitter type="area">
            <rgb name="radiance" value="8 10 12"/>
        </emitter>
    </shape>
    <shape type="sphere" id="light4">
        <transform name="toWorld">
            <scale value="0.9"/>
            <translate x="3.75" y="0" z="0"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="1.2"/>
        </emitter>
    </shape>

    <shape type="rectangle" id="floor">
        <transform name="toWorld">
            <scale value="12"/>
            <rotate x="1" angle="-90"/>
            <translate y="-4"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.4 0.4 0.4"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="backwall">
        <transform name="toWorld">
            <scale value="12"/>
            <translate z="-4"/>
        </transform>
        <bsdf type="roughplastic">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.25"/>
            <string name="intIOR" value="bk7"/>
            <float name="extIOR" value="1.0"/>
            <rgb name="diffuseReflectance" value="0.3 0.35 0.5"/>
        </bsdf>
    </shape>
</scene>
