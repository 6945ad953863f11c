<?xml version="1.0" encoding="utf-8"?>
<!-- Materials shared by box_v3.xml (an <include>d file). -->
<scene version="3.0.0">
    <bsdf type="twosided" id="white">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7 0.7 0.7"/>
        </bsdf>
    </bsdf>
    <bsdf type="diffuse" id="red">
        <rgb name="reflectance" value="0.6 0.1 0.1"/>
    </bsdf>
    <bsdf type="roughplastic" id="plastic">
        <float name="alpha" value="0.15"/>
        <string name="int_ior" value="polypropylene"/>
        <rgb name="diffuse_reflectance" value="0.1 0.2 0.6"/>
    </bsdf>
</scene>
