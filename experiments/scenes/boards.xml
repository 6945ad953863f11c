<?xml version="1.0" encoding="utf-8"?>
<!-- jaxmis scene 'boards', written by jaxmis.mitsuba.save_scene -->
<scene version="3.0.0">
    <integrator type="direct"/>

    <sensor type="perspective">
        <float name="fov" value="50.0"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <matrix value="-1.0 0.0 0.0 0.0 0.0 0.9512228189487625 -0.30850469803743646 1.7 -0.0 -0.30850469803743646 -0.9512228189487625 2.2 0.0 0.0 0.0 1.0"/>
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

    <bsdf type="twosided" id="mat_0">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5 0.5 0.5"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="mat_1">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7 0.5 0.3"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="mat_2">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.3 0.45 0.7"/>
        </bsdf>
    </bsdf>
    <bsdf type="diffuse" id="mat_3">
        <rgb name="reflectance" value="0.0 0.0 0.0"/>
    </bsdf>

    <shape type="rectangle" id="board00_tilt0">
        <transform name="to_world">
            <matrix value="0.2404163056034262 -0.1661700935788386 0.0 -0.5 0.0 0.0 1.0 0.45 -0.24041630560342614 -0.16617009357883866 0.0 -0.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="board01_tilt8">
        <transform name="to_world">
            <matrix value="0.32841478093828325 0.06023055544759448 -0.03602064909444083 0.5 0.0 0.03270567872561536 0.9902680687415704 0.45 0.08799847533485705 -0.22478349309851708 0.13443089254206309 -0.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board02_tilt15">
        <transform name="to_world">
            <matrix value="0.2543889954444656 -0.15060274926042716 0.17171865975420583 -1.5 0.0 0.0608224755990924 0.9659258262890682 0.45000000000000007 -0.22557978410477225 -0.16983650484274188 0.19364916731037093 -0.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board03_tilt22">
        <transform name="to_world">
            <matrix value="0.21135273656640363 0.17067497548322574 -0.293434749740407 1.5 0.0 0.08803254945273933 0.9271838545667874 0.45000000000000007 0.2663269057866523 -0.13544490754787086 0.23286508427726807 -0.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="board04_tilt30">
        <transform name="to_world">
            <matrix value="0.3396446258815495 -0.009302580099855906 0.022854668616212173 -0.5 0.0 0.11750000000000005 0.8660254037844385 0.75 -0.01554117465902427 -0.20330325133525473 0.49947739100227884 -1.2 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board05_tilt35">
        <transform name="to_world">
            <matrix value="0.3320938678842974 -0.04127152008494617 0.12297289139086266 0.5 0.0 0.13479046254249583 0.8191520442889918 0.75 -0.07289487577084469 -0.1880244474462242 0.5602388743385599 -1.2 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board06_tilt40">
        <transform name="to_world">
            <matrix value="0.32626677924140723 -0.05064693778176432 0.1808418162252643 -1.5 0.0 0.15105508827633674 0.766044443118978 0.75 -0.09565557361408089 -0.17274908972020148 0.6168242445550293 -1.2 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="board07_tilt45">
        <transform name="to_world">
            <matrix value="0.25527233043126263 0.10976008282590477 -0.4670641822378926 1.5 0.0 0.1661700935788386 0.7071067811865476 0.75 0.22457969034663905 -0.12476066775250327 0.5308964585212907 -1.2 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board08_tilt55">
        <transform name="to_world">
            <matrix value="0.3388354318930028 -0.01114666486559146 0.06774079663666728 -0.5 0.0 0.1925007304079131 0.5735764363510458 1.05 -0.028116722673210304 -0.1343287782077771 0.8163462844491082 -1.9 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board09_tilt60">
        <transform name="to_world">
            <matrix value="0.33456703784095476 -0.020921356870536312 0.1541993747363792 0.5 0.0 0.20351596988934312 0.49999999999999967 1.05 -0.06053839434878594 -0.11562243219503576 0.8521869236446367 -1.9 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="board10_tilt70">
        <transform name="to_world">
            <matrix value="0.33089424051321203 -0.01847675708457186 0.21601903350897633 -1.5 0.0 0.22082776588468844 0.3420201433256693 1.05 -0.07816010232327386 -0.07822216605294785 0.9145261060906552 -1.9 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board11_tilt80">
        <transform name="to_world">
            <matrix value="0.3122948541498002 0.016134717724582193 -0.3893809842386661 1.5 0.0 0.23142982195786893 0.17364817766693036 1.05 0.13443185660978985 -0.03748210763147075 0.9045599811545291 -1.9 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board12_tilt84">
        <transform name="to_world">
            <matrix value="0.3391237148773037 0.0017624657178919034 -0.07135634543870928 -0.5 0.0 0.23371264541154413 0.10452846326765325 1.3499999999999999 0.024394794686925625 -0.024500879358321903 0.9919587049532528 -2.6 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="board13_tilt87">
        <transform name="to_world">
            <matrix value="0.3212545170407358 -0.004027372050702804 0.32700781528424105 0.5 0.0 0.23467794066732472 0.05233595624294404 1.3499999999999999 -0.111335238271284 -0.011620862210213634 0.9435713202652803 -2.6 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board14_tilt89">
        <transform name="to_world">
            <matrix value="0.3399999825426281 1.3142807500088338e-06 -0.00032040465422398195 -1.5 0.0 0.23496420836175202 0.01745240643728354 1.3499999999999999 0.00010895417668499441 -0.004101315302178721 0.9998476438189997 -2.6 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board15_tilt90">
        <transform name="to_world">
            <matrix value="0.29450309925652407 0.0 -0.4997224534895772 1.5 0.0 0.2350000000000001 0.0 1.3499999999999999 0.1699056341864562 0.0 0.8661855860486004 -2.6 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <matrix value="0.6 0.0 0.0 0.0 0.0 0.0 -1.0 2.0 0.0 0.6 0.0 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
        <emitter type="area">
            <rgb name="radiance" value="8.0 7.6 6.8"/>
        </emitter>
    </shape>
</scene>
