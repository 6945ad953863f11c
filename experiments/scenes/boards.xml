<?xml version="1.0" encoding="utf-8"?>
<!-- jaxmis scene 'boards', written by jaxmis.mitsuba.save_scene -->
<scene version="3.0.0">
    <integrator type="direct"/>

    <sensor type="perspective">
        <float name="fov" value="58.0"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <matrix value="-1.0 0.0 0.0 0.0 0.0 0.9005516363645785 -0.4347490658311758 1.5 -0.0 -0.4347490658311758 -0.9005516363645785 3.0 0.0 0.0 0.0 1.0"/>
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
            <matrix value="10.0 0.0 0.0 0.0 0.0 2.0 0.0 2.0 0.0 0.0 1.0 -3.5 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_0"/>
    </shape>
    <shape type="rectangle" id="board00_tilt0">
        <transform name="to_world">
            <matrix value="0.37999999999999995 0.0 -0.0 -1.35 0.0 0.0 1.0 0.55 0.0 -0.26 0.0 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board01_tilt89">
        <transform name="to_world">
            <matrix value="0.35708319589864523 -0.001551959383274959 0.34196805200122826 -0.45 0.0 0.2599604007406618 0.017452406437283532 0.9000000000000001 -0.12996765446375402 -0.004263973361458673 0.9395495010482594 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board02_tilt45">
        <transform name="to_world">
            <matrix value="0.19000000000000003 0.15921683328090655 -0.6123724356957947 0.45000000000000007 0.0 0.1838477631085024 0.7071067811865474 0.45000000000000007 0.3290896534380867 -0.09192388155425113 0.3535533905932739 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board03_tilt70">
        <transform name="to_world">
            <matrix value="-0.12996765446375402 0.08356238925925008 -0.8830222215594892 1.35 0.0 0.2443200814043362 0.34202014332566866 1.1 0.35708319589864523 0.03041422239453284 -0.32139380484326946 -1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board04_tilt15">
        <transform name="to_world">
            <matrix value="-0.35708319589864523 -0.08589518328283152 0.08852132690137687 -1.35 0.0 0.06729295172665539 0.9659258262890683 0.85 -0.12996765446375413 0.23599507650949586 -0.24321034680169398 -0.45000000000000007 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board05_tilt80">
        <transform name="to_world">
            <matrix value="-0.12996765446375413 -0.042425736903299066 0.9254165783983234 -0.45 0.0 0.2560500157831741 0.17364817766693033 0.5 -0.35708319589864523 0.01544170539961004 -0.33682408883346515 -0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board06_tilt30">
        <transform name="to_world">
            <matrix value="0.19 -0.19499999999999998 0.4330127018922194 0.45 0.0 0.13000000000000006 0.8660254037844385 1.05 -0.3290896534380866 -0.11258330249197707 0.2500000000000001 -0.45000000000000007 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board07_tilt87">
        <transform name="to_world">
            <matrix value="-0.35708319589864523 0.004653987326377451 -0.341551416606005 1.35 0.0 0.25964367903618923 0.052335956242944 0.6 0.12996765446375408 0.012786725089649842 -0.9384048047077379 -0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board08_tilt60">
        <transform name="to_world">
            <matrix value="0.3290896534380866 0.06500000000000006 -0.43301270189221974 -1.35 0.0 0.22516660498395402 0.49999999999999994 0.75 0.19000000000000017 -0.11258330249197696 0.7499999999999998 0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board09_tilt8">
        <transform name="to_world">
            <matrix value="-0.29109688838521164 -0.16549833166237796 0.08945874489878401 -0.44999999999999996 0.0 0.03618500624961707 0.9902680687415703 0.95 -0.244259291680885 0.19723323132698695 -0.10661278062209477 0.45 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board10_tilt84">
        <transform name="to_world">
            <matrix value="0.2687005768508881 -0.01921732415292733 0.7032331762534042 0.45 0.0 0.258575692795751 0.10452846326765353 0.7 -0.2687005768508881 -0.019217324152927373 0.7032331762534042 0.45000000000000007 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board11_tilt35">
        <transform name="to_world">
            <matrix value="-0.244259291680885 0.16315178661525453 -0.43938504177070525 1.35 0.0 0.14912987345127204 0.8191520442889917 0.35 0.29109688838521164 0.13690060397477447 -0.3686878264946127 0.44999999999999996 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board12_tilt90">
        <transform name="to_world">
            <matrix value="-0.033119182244110146 0.0 0.9961946980917455 -1.35 0.0 0.2599999999999999 0.0 0.4 -0.3785539852748634 0.0 -0.08715574274765825 1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_1"/>
    </shape>
    <shape type="rectangle" id="board13_tilt55">
        <transform name="to_world">
            <matrix value="-0.18999999999999992 -0.1291502588719601 0.7094064799162225 -0.45000000000000007 0.0 0.21297953151513793 0.5735764363510462 0.8 -0.3290896534380867 0.07456493672563602 -0.40957602214449573 1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_2"/>
    </shape>
    <shape type="rectangle" id="board14_tilt40">
        <transform name="to_world">
            <matrix value="0.35708319589864523 -0.0681206838596401 0.21984631039295416 0.44999999999999996 0.0 0.16712477851850027 0.7660444431189781 0.4 -0.12996765446375413 -0.18716004070216818 0.6040227735550536 1.35 0.0 0.0 0.0 1.0"/>
        </transform>
        <ref id="mat_3"/>
    </shape>
    <shape type="rectangle" id="board15_tilt22">
        <transform name="to_world">
            <matrix value="-1.1102230246251565e-16 0.2410678021873648 -0.37460659341591185 1.35 0.0 0.0973977142881371 0.9271838545667875 0.95 0.38 1.1102230246251565e-16 -1.0944654347019471e-16 1.35 0.0 0.0 0.0 1.0"/>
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
