<?xml version="1.0" encoding="utf-8"?>
<!-- jaxmis scene 'teaser-hall', written by jaxmis.mitsuba.save_scene -->
<scene version="3.0.0">
    <integrator type="direct"/>

    <sensor type="perspective">
        <float name="fov" value="80.0"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <matrix value="-1.0 0.0 0.0 0.0 0.0 0.9604663660846076 -0.278396048140466 2.4 -0.0 -0.278396048140466 -0.9604663660846076 3.9 0.0 0.0 0.0 1.0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="20"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="256"/>
            <integer name="height" value="256"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="mat_0">
        <rgb name="reflectance" value="0.5 0.5 0.5"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_1">
        <rgb name="reflectance" value="0.6 0.6 0.6"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_2">
        <rgb name="reflectance" value="0.6 0.3 0.2"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_3">
        <rgb name="reflectance" value="0.2 0.4 0.6"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_4">
        <rgb name="reflectance" value="0.45 0.45 0.45"/>
    </bsdf>
    <bsdf type="diffuse" id="mat_5">
        <rgb name="reflectance" value="0.0 0.0 0.0"/>
    </bsdf>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <matrix value="6.0 0.0 -0.0 0.0 0.0 2.4492935982947064e-16 1.0 0.0 0.0 -4.0 6.123233995736766e-17 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <matrix value="6.0 0.0 0.0 0.0 0.0 4.440892098500626e-16 -1.0 3.0 0.0 4.0 1.1102230246251565e-16 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="backwall">
        <transform name="to_world">
            <matrix value="6.0 0.0 0.0 0.0 0.0 1.5 0.0 1.5 0.0 0.0 1.0 -4.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="frontwall">
        <transform name="to_world">
            <matrix value="-6.0 0.0 1.4802973661668753e-16 0.0 0.0 1.5 0.0 1.5 -8.881784197001252e-16 0.0 -1.0 4.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="leftwall">
        <transform name="to_world">
            <matrix value="0.0 0.0 1.0 -6.0 0.0 1.5 0.0 1.5 -4.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="rightwall">
        <transform name="to_world">
            <matrix value="0.0 0.0 -1.0 6.0 0.0 1.5 0.0 1.5 4.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="ply" id="partition0">
        <string name="filename" value="meshes/teaser_hall_6.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_4"/>
    </shape>
    <shape type="ply" id="partition1">
        <string name="filename" value="meshes/teaser_hall_7.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_4"/>
    </shape>
    <shape type="ply" id="partition2">
        <string name="filename" value="meshes/teaser_hall_8.ply"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mat_4"/>
    </shape>
    <shape type="rectangle" id="light0">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -5.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="1.1678607345450611 1.1678607345450611 1.1678607345450611"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light1">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -3.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="442.93339520504117 442.93339520504117 442.93339520504117"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light2">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -5.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="124.08144614184131 124.08144614184131 124.08144614184131"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light3">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -3.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="0.7641533663293846 0.7641533663293846 0.7641533663293846"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light4">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -4.5 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 1.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="22.743889735018886 22.743889735018886 22.743889735018886"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light5">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -2.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="2.7277973905842594 2.7277973905842594 2.7277973905842594"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light6">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -0.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="0.5 0.5 0.5"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light7">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -2.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="189.63450953661248 189.63450953661248 189.63450953661248"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light8">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -0.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="34.75963980887803 34.75963980887803 34.75963980887803"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light9">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 -1.5 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 1.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="9.737415199543781 9.737415199543781 9.737415199543781"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light10">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 0.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="1034.569040557395 1034.569040557395 1034.569040557395"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light11">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 2.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="1581.1388300841897 1581.1388300841897 1581.1388300841897"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light12">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 0.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="4.168911117358945 4.168911117358945 4.168911117358945"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light13">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 2.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="81.18883695943613 81.18883695943613 81.18883695943613"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light14">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 1.5 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 1.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="289.81969766924834 289.81969766924834 289.81969766924834"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light15">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 3.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="14.881757208156587 14.881757208156587 14.881757208156587"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light16">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 5.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -3.4 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="1.7848494234130328 1.7848494234130328 1.7848494234130328"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light17">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 3.8 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="6.37137492851567 6.37137492851567 6.37137492851567"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light18">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 5.2 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="676.9380900112723 676.9380900112723 676.9380900112723"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="light19">
        <transform name="to_world">
            <matrix value="0.125 0.0 0.0 4.5 0.0 0.0 -1.0 2.98 0.0 0.125 0.0 1.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_5"/>
        <emitter type="area">
            <rgb name="radiance" value="53.123391544702045 53.123391544702045 53.123391544702045"/>
        </emitter>
    </shape>
</scene>
