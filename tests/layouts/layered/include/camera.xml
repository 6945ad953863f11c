<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="24"/>

    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world">
            <lookat origin="0, 1, 3.5" target="0, 0.8, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="18"/>
            <!-- no rfilter: Mitsuba's default gaussian -->
        </film>
    </sensor>
</scene>
