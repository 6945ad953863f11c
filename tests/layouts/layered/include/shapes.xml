<scene version="3.0.0">
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="2"/>
        </transform>
        <ref id="wall"/>
    </shape>
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <scale value="2"/>
            <translate z="-1.5"/>
        </transform>
        <ref id="wall"/>
    </shape>
    <shape type="obj" id="panel">
        <string name="filename" value="meshes/panel.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="glossy"/>
    </shape>
    <shape type="obj" id="block">
        <string name="filename" value="block.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="wall"/>
    </shape>
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale value="0.4"/>
            <rotate x="1" angle="90"/>
            <translate y="2"/>
        </transform>
        <ref id="ceiling-light"/>
    </shape>
</scene>
