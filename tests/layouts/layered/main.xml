<?xml version="1.0" encoding="utf-8"?>
<!--
    The layout of Mitsuba's published scenes, for the file resolver: the scene is split into
    included fragments (include/), whose meshes are named relative to *this* file's folder
    (meshes/; include/meshes/ holds decoys of the same names that Mitsuba does not read);
    <path> adds library/, searched before this folder (block.obj here is a decoy); the area
    emitter is declared after the includes and referenced by id from inside them; $spp and
    $res come from <default>s in an included file; the walls' reflectance is a spectrum and
    the film has Mitsuba's default (gaussian) filter.
-->
<scene version="3.0.0">
    <path value="library"/>
    <include filename="include/camera.xml"/>
    <include filename="include/materials.xml"/>
    <include filename="include/shapes.xml"/>

    <emitter type="area" id="ceiling-light">
        <rgb name="radiance" value="9, 8, 6"/>
    </emitter>
</scene>
