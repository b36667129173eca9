// 'plain': one texture fetch per fragment (the head-on image of the dataset, no BTF): the floor of
// every source's cost, and the fetch-matched baselines (FETCHES fetches at spread-out offsets).
uniform sampler2D tex0;
uniform vec4 tex0_g0;
uniform vec4 tex0_g1;
uniform float tex0_maxlod;
uniform float tex0_tpm;       // texels per mm
#ifndef FETCHES
#define FETCHES 1
#endif
vec3 shade(Frag F) {
    vec2 st = F.uv * tex0_tpm;
    float lod = F.lod_mm + log2(tex0_tpm);
    vec3 c = vec3(0.0);
    for (int k = 0; k < FETCHES; ++k) {
        c += atlas_lod(tex0, tex0_g0, tex0_g1, tex0_maxlod, 0.0, st + vec2(float(k) * 7.0, float(k) * 3.0), lod).rgb;
    }
    return c * (1.0 / float(FETCHES));
}
