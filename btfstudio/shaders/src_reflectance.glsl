// LM / PLM / PLM-C per fragment (thesis 8.1, 8.2.5): the one-lobe Lafortune model of each of the three
// nearest views at the fragment's light, its mapping polynomials interpolated between the three nearest
// lights (linear in the coefficients, so the mapped values blend with the light weights), then the views
// blended with their weights. Parameters: 4 pages per view (rho rgb + n_r, D_r + n_g, D_g + n_b, D_b).
// Mappings (PLM, PLM-C): one table row per (view, light cell, channel) holding, for 256 encoded values,
// the three cell lights' polynomial (rgb) and their identity flags (a).
uniform sampler2D par_tex;
uniform vec4 par_g0;
uniform vec4 par_g1;
uniform float par_maxlod;
uniform float par_tpm;
uniform float white;
#ifdef MAPPED
uniform sampler2D map_tex;
uniform int map_cols;         // rows per texture row
uniform int map_n;            // samples per table row
uniform vec2 map_inv;         // 1 / texture size
uniform int n_lcells;

vec4 map_fetch(int row, float x) {
    int r = row / map_cols;
    int c = row - r * map_cols;
    float s = float(c * map_n) + 0.5 + x * float(map_n - 1);
    return textureLod(map_tex, vec2(s, float(r) + 0.5) * map_inv, 0.0);
}
float enc1(float v) {
    v = clamp(v / white, 0.0, 1.0);
    return v <= 0.0031308 ? v * 12.92 : 1.055 * pow(v, 1.0 / 2.4) - 0.055;
}
float dec1(float y) {
    return (y <= 0.04045 ? y / 12.92 : pow((y + 0.055) / 1.055, 2.4)) * white;
}
#endif

float lobe(float rho, vec3 D, float n, vec3 u) {
    float s = dot(D, u);
    if (s <= 1e-9) return 0.0;
    return rho * exp(min(n * log(s), 80.0));
}

vec3 shade(Frag F) {
    DirW V = view_weights(F);
#ifdef MAPPED
    DirW L = light_weights(F);
#endif
    vec2 st = F.uv * par_tpm;
    float lod = F.lod_mm + log2(par_tpm);
    vec3 c = vec3(0.0);
    for (int i = 0; i < 3; ++i) {
        float base = float(int(V.idx[i]) * 4);
        vec4 p0 = atlas_lod(par_tex, par_g0, par_g1, par_maxlod, base, st, lod);
        vec4 p1 = atlas_lod(par_tex, par_g0, par_g1, par_maxlod, base + 1.0, st, lod);
        vec4 p2 = atlas_lod(par_tex, par_g0, par_g1, par_maxlod, base + 2.0, st, lod);
        vec4 p3 = atlas_lod(par_tex, par_g0, par_g1, par_maxlod, base + 3.0, st, lod);
        vec3 y = vec3(lobe(p0.x, p1.xyz, p0.w, F.l), lobe(p0.y, p2.xyz, p1.w, F.l), lobe(p0.z, p3.xyz, p2.w, F.l));
#ifdef MAPPED
        int row0 = (int(V.idx[i]) * n_lcells + L.cell) * 3;
        for (int ch = 0; ch < 3; ++ch) {
            vec4 t = map_fetch(row0 + ch, enc1(y[ch]));
            int flags = int(t.a + 0.5);
            bool ident = true;
            for (int j = 0; j < 3; ++j) {
                if (L.w[j] > 0.0 && ((flags >> j) & 1) == 0) ident = false;
            }
            if (!ident) y[ch] = dec1(clamp(dot(L.w, t.rgb), 0.0, 1.0));
        }
#endif
        c += V.w[i] * y;
    }
    return c;
}
