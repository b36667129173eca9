// main() of every source on the interactive (deferred) path: the fragment's Frag from the G-buffer
// (gbuffer.frag), then exactly source_main.glsl's shading; pixels of other groups or uncovered are kept.
uniform sampler2D gbuf_v;
uniform sampler2D gbuf_l;
uniform sampler2D gbuf_uv;
uniform float group_id;
layout(location = 0) out vec4 o_colour;
void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec4 g2 = texelFetch(gbuf_uv, px, 0);
    if (g2.w < 0.5 || abs(g2.z - group_id) > 0.25) discard;
    vec4 g0 = texelFetch(gbuf_v, px, 0);
    vec4 g1 = texelFetch(gbuf_l, px, 0);
    Frag F;
    F.v = g0.xyz;
    F.att = g0.w;
    F.l = g1.xyz;
    F.lod_mm = g1.w;
    F.uv = g2.xy;
    vec3 c = F.att > 0.0 ? shade(F) * F.att : vec3(0.0);
    o_colour = vec4(c, 1.0);
}
