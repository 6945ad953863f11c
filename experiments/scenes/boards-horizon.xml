<?xml version="1.0" encoding="utf-8"?>
<!-- jaxmis scene 'boards-horizon', written by jaxmis.mitsuba.save_scene -->
<scene version="3.0.0">
    <integrator type="direct"/>

    <sensor type="perspective">
        <float name="fov" value="60.0"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <matrix value="-1.0 0.0 0.0 0.0 0.0 0.8837879163470618 -0.4678877204190327 1.5 -0.0 -0.4678877204190327 -0.8837879163470618 2.6 0.0 0.0 0.0 1.0"/>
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
        <rgb name="reflectance" value="0.4 0.4 0.4"/>
    </bsdf>
    <bsdf type="twosided" id="mat_1">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5 0.5 0.5"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="mat_2">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7 0.5 0.3"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="mat_3">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.3 0.45 0.7"/>
        </bsdf>
    </bsdf>
    <bsdf type="diffuse" id="mat_4">
        <rgb name="reflectance" value="0.0 0.0 0.0"/>
    </bsdf>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <matrix value="10.0 0.0 -0.0 0.0 0.0 6.123233995736766e-16 1.0 0.0 0.0 -10.0 6.123233995736766e-17 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="backwall">
        <transform name="to_world">
            <matrix value="10.0 0.0 0.0 0.0 0.0 2.0 0.0 2.0 0.0 0.0 1.0 -2.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="board00_tilt0">
        <transform name="to_world">
            <matrix value="0.3400000000000001 0.0 -0.0 -1.35 0.0 0.0 1.0 0.6 0.0 -0.23499999999999988 0.0 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board01_tilt89">
        <transform name="to_world">
            <matrix value="0.31949549106720887 -0.0014027325194985174 0.34196805200122843 -0.45000000000000007 0.0 0.23496420836175191 0.01745240643728345 0.6 -0.11628684873072737 -0.003853975922856856 0.9395495010482593 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board02_tilt45">
        <transform name="to_world">
            <matrix value="0.17000000000000004 0.14390752238851168 -0.6123724356957946 0.44999999999999996 0.0 0.1661700935788387 0.7071067811865474 0.6 0.2944486372867092 -0.0830850467894193 0.3535533905932738 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board03_tilt70">
        <transform name="to_world">
            <matrix value="-0.11628684873072725 0.07552754413816831 -0.8830222215594892 1.35 0.0 0.22082776588468844 0.3420201433256685 0.6 0.31949549106720887 0.027489777933520032 -0.32139380484326935 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board04_tilt15">
        <transform name="to_world">
            <matrix value="-0.3194954910672088 -0.07763603104409783 0.08852132690137691 -1.35 0.0 0.060822475599092374 0.9659258262890683 0.6 -0.11628684873072742 0.21330324222973662 -0.24321034680169396 -0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board05_tilt80">
        <transform name="to_world">
            <matrix value="-0.11628684873072737 -0.03834633912413571 0.9254165783983234 -0.45 0.0 0.23142982195786888 0.17364817766693041 0.6 -0.31949549106720887 0.013956926034262906 -0.33682408883346515 -0.45000000000000007 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board06_tilt30">
        <transform name="to_world">
            <matrix value="0.17000000000000004 -0.17624999999999996 0.43301270189221935 0.45 0.0 0.11750000000000005 0.8660254037844386 0.6 -0.2944486372867091 -0.10175798494467156 0.2500000000000001 -0.44999999999999996 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board07_tilt87">
        <transform name="to_world">
            <matrix value="-0.31949549106720887 0.004206488544994946 -0.34155141660600513 1.35 0.0 0.23467794066732484 0.05233595624294384 0.6 0.11628684873072734 0.01155723229256811 -0.9384048047077379 -0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board08_tilt60">
        <transform name="to_world">
            <matrix value="0.294448637286709 0.05875000000000008 -0.43301270189221974 -1.35 0.0 0.20351596988934306 0.5 0.6 0.17000000000000012 -0.10175798494467148 0.7499999999999998 0.44999999999999996 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board09_tilt8">
        <transform name="to_world">
            <matrix value="-0.26045511066045246 -0.14958503054099542 0.08945874489878383 -0.45000000000000007 0.0 0.03270567872561536 0.9902680687415703 0.6 -0.21854778729342345 0.17826849754554586 -0.10661278062209452 0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board10_tilt84">
        <transform name="to_world">
            <matrix value="0.2404163056034262 -0.017369504522838183 0.7032331762534042 0.45 0.0 0.23371264541154424 0.10452846326765346 0.6 -0.2404163056034262 -0.017369504522838197 0.7032331762534042 0.45000000000000007 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board11_tilt35">
        <transform name="to_world">
            <matrix value="-0.21854778729342345 0.1474641148253263 -0.4393850417707049 1.35 0.0 0.13479046254249583 0.8191520442889918 0.6 0.2604551106604525 0.12373708436181541 -0.36868782649461246 0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board12_tilt90">
        <transform name="to_world">
            <matrix value="-0.029632952534203838 0.0 0.9961946980917454 -1.35 0.0 0.235 0.0 0.6 -0.33870619735119356 0.0 -0.08715574274765832 1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board13_tilt55">
        <transform name="to_world">
            <matrix value="-0.1699999999999999 -0.11673196474965619 0.7094064799162225 -0.45000000000000007 0.0 0.19250073040791305 0.5735764363510462 0.6 -0.2944486372867091 0.06739523127124791 -0.40957602214449573 1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board14_tilt40">
        <transform name="to_world">
            <matrix value="0.31949549106720887 -0.06157061810390546 0.21984631039295402 0.45 0.0 0.15105508827633674 0.7660444431189779 0.6 -0.11628684873072725 -0.1691638829423442 0.6040227735550538 1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board15_tilt22">
        <transform name="to_world">
            <matrix value="0.0 0.217888205823195 -0.374606593415912 1.35 0.0 0.0880325494527393 0.9271838545667874 0.6 0.33999999999999997 1.1102230246251565e-16 0.0 1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <matrix value="1.6 0.0 0.0 0.0 0.0 0.0 -1.0 1.6 0.0 1.6 0.0 0.0 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_4"/>
        <emitter type="area">
            <rgb name="radiance" value="3.0 2.85 2.55"/>
        </emitter>
    </shape>
</scene>
