// The probabilistic (MRF) BTF model per fragment (thesis 7.5): the nine (view, light) pairs' cluster
// indices (one fetch per view: the three lights of the fragment's light cell) pick the subspace images
// (mip-mapped pages) blended with the pair weights, then the range map relights the blend:
// parallax (texture coordinates shifted by h tan(theta_v) towards the view azimuth, 7.5.3) and bump
// shading ambient + max(0, n.l) normalised by its mean over the range map for that light (relight.py).
uniform sampler2D sub_tex;
uniform vec4 sub_g0;
uniform vec4 sub_g1;
uniform float sub_maxlod;
uniform float sub_tpm;
uniform usampler2D cidx_tex;     // (light cells, views): 3 cluster ids packed 10 bits each
uniform sampler2D rel_tex;       // relief page: (normal xyz, height) in texel units
uniform vec4 rel_g0;
uniform vec4 rel_g1;
uniform float rel_maxlod;
uniform sampler2D norm_tex;      // mean shading over the range map per light (projected disc)
uniform float ambient;
uniform int relight;             // 0 none, 1 bump, 2 parallax + bump (displacement: bump, geometry in VS)
uniform float h_mean;

vec3 shade(Frag F) {
    DirW V = view_weights(F);
    DirW L = light_weights(F);
    vec2 st = F.uv * sub_tpm;
    float lod = F.lod_mm + log2(sub_tpm);
    if (relight == 2) {
        float h = atlas_lod(rel_tex, rel_g0, rel_g1, rel_maxlod, 0.0, st, lod).w;
        float r = length(F.v.xy);
        float tv = min(atan(r, F.v.z), radians(80.0));
        if (r > 0.0) st += (tan(tv) * (h - h_mean) / r) * F.v.xy;
    }
    // the nine pairs' subspaces: one fetch per view gives the cluster ids of the cell's three lights.
    // Every pair is fetched (a SIMD renderer runs skipped fetches masked anyway); equal subspaces of
    // different pairs read the same texels, so the cache, not the shader, merges them.
    vec3 col = vec3(0.0);
    for (int i = 0; i < 3; ++i) {
        uint cids = texelFetch(cidx_tex, ivec2(L.cell, int(V.idx[i])), 0).r;
        vec3 pages = vec3(float(cids & 1023u), float((cids >> 10) & 1023u), float((cids >> 20) & 1023u));
        for (int j = 0; j < 3; ++j) {
            col += (V.w[i] * L.w[j]) * atlas_lod(sub_tex, sub_g0, sub_g1, sub_maxlod, pages[j], st, lod).rgb;
        }
    }
    if (relight > 0) {
        vec3 nr = atlas_lod(rel_tex, rel_g0, rel_g1, rel_maxlod, 0.0, st, lod).xyz;
        float len = length(nr);
        nr = len > 0.0 ? nr / len : vec3(0.0, 0.0, 1.0);
        float S = textureLod(norm_tex, dir_project(F.l) / PI + 0.5, 0.0).r;
        col *= (ambient + max(dot(nr, F.l), 0.0)) / S;
    }
    return col;
}
