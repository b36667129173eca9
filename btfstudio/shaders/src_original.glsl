// 'original': the measured BTF (tiled, mip-mapped pages v * L + l), blended over the 3 x 3 nearest
// (view, light) pairs with w = w_v * w_l (thesis eq. 4.14): 4 lookup fetches + 9 image fetches.
uniform sampler2D img_tex;
uniform vec4 img_g0;
uniform vec4 img_g1;
uniform float img_maxlod;
uniform float img_tpm;
uniform int n_lights;
vec3 shade(Frag F) {
    DirW V = view_weights(F);
    DirW L = light_weights(F);
    vec2 st = F.uv * img_tpm;
    float lod = F.lod_mm + log2(img_tpm);
    vec3 pv = vec3(V.idx) * float(n_lights);
    vec3 pl = vec3(L.idx);
    vec3 c = vec3(0.0);
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            c += (V.w[i] * L.w[j]) * atlas_lod(img_tex, img_g0, img_g1, img_maxlod, pv[i] + pl[j], st, lod).rgb;
        }
    }
    return c;
}
