<scene version="3.0.0">
    <bsdf type="diffuse" id="wall">
        <rgb name="reflectance" value="0.7, 0.65, 0.6"/>
    </bsdf>
    <bsdf type="roughplastic" id="glossy">
        <rgb name="diffuse_reflectance" value="0.2, 0.3, 0.5"/>
        <float name="alpha" value="0.2"/>
    </bsdf>
</scene>
