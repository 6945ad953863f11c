<?xml version="1.0" encoding="utf-8"?>
<!-- jaxmis scene 'room', written by jaxmis.mitsuba.save_scene -->
<scene version="3.0.0">
    <integrator type="direct"/>

    <sensor type="perspective">
        <float name="fov" value="62.0"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <matrix value="-0.6332377902572627 -0.17672284684789324 -0.753511072507946 2.0 0.0 0.9735822289983938 -0.22833668863877152 1.55 0.773957299203321 -0.14459142014827628 -0.6165090593246831 2.2 0.0 0.0 0.0 1.0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="16"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="256"/>
            <integer name="height" value="256"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="mat_0">
        <rgb name="reflectance" value="0.55 0.45 0.35"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_1">
        <rgb name="reflectance" value="0.75 0.75 0.75"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_2">
        <rgb name="reflectance" value="0.6 0.6 0.6"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_3">
        <rgb name="reflectance" value="0.55 0.35 0.2"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_4">
        <rgb name="reflectance" value="0.25 0.35 0.55"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_5">
        <rgb name="reflectance" value="0.5 0.5 0.5"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_6">
        <rgb name="reflectance" value="0.7 0.2 0.15"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_7">
        <rgb name="reflectance" value="0.2 0.5 0.25"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_8">
        <rgb name="reflectance" value="0.0 0.0 0.0"/>
    </bsdf>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <matrix value="3.0 0.0 -0.0 0.0 0.0 1.8369701987210297e-16 1.0 0.0 0.0 -3.0 6.123233995736766e-17 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <matrix value="3.0 0.0 0.0 0.0 0.0 0.0 -1.0 2.8 0.0 3.0 0.0 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="backwall">
        <transform name="to_world">
            <matrix value="3.0 0.0 0.0 0.0 0.0 1.4 0.0 1.4 0.0 0.0 1.0 -3.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="frontwall">
        <transform name="to_world">
            <matrix value="-3.0 0.0 1.4802973661668756e-16 0.0 0.0 1.4 0.0 1.4 -4.440892098500626e-16 0.0 -1.0 3.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="leftwall">
        <transform name="to_world">
            <matrix value="0.0 0.0 1.0 -3.0 0.0 1.4 0.0 1.4 -3.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="rightwall">
        <transform name="to_world">
            <matrix value="0.0 0.0 -1.0 3.0 0.0 1.4 0.0 1.4 3.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="ply" id="table">
        <string name="filename" value="meshes/room_6.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_3"/>
    </shape>
    <shape type="ply" id="chair_front">
        <string name="filename" value="meshes/room_7.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_4"/>
    </shape>
    <shape type="ply" id="chair_back">
        <string name="filename" value="meshes/room_8.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_4"/>
    </shape>
    <shape type="ply" id="shelf">
        <string name="filename" value="meshes/room_9.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_3"/>
    </shape>
    <shape type="ply" id="box_floor">
        <string name="filename" value="meshes/room_10.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_5"/>
    </shape>
    <shape type="ply" id="box_table">
        <string name="filename" value="meshes/room_11.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_6"/>
    </shape>
    <shape type="ply" id="box_shelf">
        <string name="filename" value="meshes/room_12.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_7"/>
    </shape>
    <shape type="rectangle" id="window">
        <transform name="to_world">
            <matrix value="0.0 0.0 1.0 -2.999 0.0 0.8999999999999999 0.0 1.4 -1.2 0.0 0.0 -0.30000000000000004 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_8"/>
        <emitter type="area">
            <rgb name="radiance" value="12.0 11.4 10.0"/>
        </emitter>
    </shape>
</scene>
