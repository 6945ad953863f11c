<scene version="3.0.0">
    <bsdf type="diffuse" id="wall">
        <!-- a measured-style reflectance: wavelength:value pairs (converted to RGB) -->
        <spectrum name="reflectance" value="400:0.52, 440:0.58, 480:0.63, 520:0.66, 560:0.68,
                                            600:0.70, 640:0.71, 680:0.71, 700:0.70"/>
    </bsdf>
    <bsdf type="roughplastic" id="glossy">
        <rgb name="diffuse_reflectance" value="0.2, 0.3, 0.5"/>
        <float name="alpha" value="0.2"/>
    </bsdf>
</scene>
