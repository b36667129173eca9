// Barycentric weights of a direction from the precomputed lookup (render/lookup.py, thesis 4.2):
// two fetches find the cell (triangle or boundary wedge) holding the texel centre and its affine map;
// near a cell boundary a short walk moves to the neighbour across the most negative weight, so the
// weights equal core.geometry.HemisphereTriangulation.weights (radial clamp outside the cap included).
uniform int max_walk;   // 6; a uniform, so that the compiler keeps the walk a loop (unrolled, it would run masked)

struct DirW {
    uvec3 idx;   // sample direction indices
    vec3 w;      // weights, non-negative, summing to 1
    int cell;    // the cell (for per-cell tables)
};

vec2 dir_project(vec3 d) {
    float r = length(d.xy);
    if (r <= 0.0) return vec2(0.0);
    float th = min(atan(r, d.z), HALF_PI);
    return (th / r) * d.xy;
}

// one cell's weights at p; k >= 0: p lies beyond the cell's edge k (walk to that neighbour)
vec3 dir_eval(uvec4 a, uvec4 b, vec2 p, out int k) {
    vec4 A = uintBitsToFloat(a);
    k = -1;
    if ((b.w & 0x80000000u) == 0u) {
        vec2 c = uintBitsToFloat(b.xy);
        float w0 = A.x * p.x + A.y * p.y + c.x;
        float w1 = A.z * p.x + A.w * p.y + c.y;
        vec3 w = vec3(w0, w1, 1.0 - w0 - w1);
        float m = min(w.x, min(w.y, w.z));
        if (m < -1e-5) k = (w.x == m) ? 0 : ((w.y == m) ? 1 : 2);
        return w;
    }
    vec2 pa = A.xy;
    vec2 pb = A.zw;
    float side = (pb.x - pa.x) * (p.y - pa.y) - (pb.y - pa.y) * (p.x - pa.x);
    float t = (pa.x * p.y - pa.y * p.x) / ((pa.x - pb.x) * p.y - (pa.y - pb.y) * p.x);
    if (side > 1e-6) k = 2; else if (t < -1e-6) k = 0; else if (t > 1.0 + 1e-6) k = 1;
    t = clamp(t, 0.0, 1.0);
    return vec3(1.0 - t, t, 0.0);
}

DirW dir_weights(usampler2D lut0, usampler2D lut1, usampler2D cells, int N, vec3 d) {
    vec2 p = dir_project(d);
    ivec2 tc = clamp(ivec2(floor((p / PI + 0.5) * float(N))), ivec2(0), ivec2(N - 1));
    uvec4 a = texelFetch(lut0, tc, 0);
    uvec4 b = texelFetch(lut1, tc, 0);
    // fast path, branch-free: the texel's cell (a triangle or a boundary wedge) holds p
    vec4 A = uintBitsToFloat(a);
    vec2 c = uintBitsToFloat(b.xy);
    float w0 = A.x * p.x + A.y * p.y + c.x;
    float w1 = A.z * p.x + A.w * p.y + c.y;
    float t = (A.x * p.y - A.y * p.x) / ((A.x - A.z) * p.y - (A.y - A.w) * p.x);
    float side = (A.z - A.x) * (p.y - A.y) - (A.w - A.y) * (p.x - A.x);
    bool wedge = b.w >= 0x80000000u;
    vec3 w = wedge ? vec3(1.0 - t, t, 0.0) : vec3(w0, w1, 1.0 - w0 - w1);
    bool walk = wedge ? (side > 1e-6 || t < -1e-6 || t > 1.0 + 1e-6) : (min(w.x, min(w.y, w.z)) < -1e-5);
    // p beyond the cell (within a lookup texel of a cell boundary): walk to the neighbours. A loop, not
    // an if: a SIMD renderer (llvmpipe) skips a loop that no lane enters but runs masked if-bodies.
    int k = -1;
    for (int it = 0; walk && it <= max_walk; ++it) {
        if (k >= 0) {
            int next = int(texelFetch(cells, ivec2(2, int(b.w & 0x7fffffffu)), 0)[k]);
            a = texelFetch(cells, ivec2(0, next), 0);
            b = texelFetch(cells, ivec2(1, next), 0);
        }
        w = dir_eval(a, b, p, k);
        walk = k >= 0;
    }
    DirW R;
    R.w = max(w, vec3(0.0));   // within 1e-5 of pair_weights' clip-and-renormalise
    R.idx = uvec3(b.z & 1023u, (b.z >> 10) & 1023u, (b.z >> 20) & 1023u);
    R.cell = int(b.w & 0x7fffffffu);
    return R;
}

uniform usampler2D vlut0;
uniform usampler2D vlut1;
uniform usampler2D vcells;
uniform int vlut_n;
uniform usampler2D llut0;
uniform usampler2D llut1;
uniform usampler2D lcells;
uniform int llut_n;

DirW view_weights(Frag F) { return dir_weights(vlut0, vlut1, vcells, vlut_n, F.v); }
DirW light_weights(Frag F) { return dir_weights(llut0, llut1, lcells, llut_n, F.l); }
