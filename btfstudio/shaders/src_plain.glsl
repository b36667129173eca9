// 'plain': one texture fetch per fragment (the head-on image of the dataset, no BTF): the floor of
// every source's cost, and the fetch-matched baselines (FETCHES fetches at spread-out offsets).
uniform sampler2D tex0_tex;
uniform vec4 tex0_g0;
uniform vec4 tex0_g1;
uniform float tex0_maxlod;
uniform float tex0_tpm;       // texels per mm
uniform float page_stride;    // baselines: fetch k reads page (k * stride) mod pages, as spread as a source's
uniform float n_pages;
#ifndef FETCHES
#define FETCHES 1
#endif
#ifndef IFETCHES
#define IFETCHES 0
#endif
#if IFETCHES > 0
uniform usampler2D itex;      // integer lookups (a source's direction tables, cluster index)
#endif
vec3 shade(Frag F) {
    vec2 st = F.uv * tex0_tpm;
    float lod = F.lod_mm + log2(tex0_tpm);
    vec3 c = vec3(0.0);
    for (int k = 0; k < FETCHES; ++k) {
        float page = mod(float(k) * page_stride, n_pages);
        c += atlas_lod(tex0_tex, tex0_g0, tex0_g1, tex0_maxlod, page, st + vec2(float(k) * 7.0, float(k) * 3.0), lod).rgb;
    }
#if IFETCHES > 0
    ivec2 ic = ivec2(st * 4.0);
    uint acc = 0u;
    for (int k = 0; k < IFETCHES; ++k) {
        acc += texelFetch(itex, (ic + ivec2(k * 17, k * 5)) & ivec2(511), 0).x;
    }
    c.r += float(acc & 1u) * 1e-30;
#endif
    return c * (1.0 / float(FETCHES));
}
