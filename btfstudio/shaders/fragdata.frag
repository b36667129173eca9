// The fragment-data pass: per-fragment (θv, φv, θl, φl), uv, level of detail, light factor, world
// position and primitive, read back by the CPU reference renderer and the angle test.
uniform int object_id;
layout(location = 0) out vec4 o_dirs;
layout(location = 1) out vec4 o_uv;
layout(location = 2) out vec4 o_pos;
layout(location = 3) out vec4 o_id;
void main() {
    Frag F = frag_setup();
    o_dirs = vec4(sph(F.v), sph(F.l));
    o_uv = vec4(F.uv, F.lod_mm, F.att);
    o_pos = vec4(w_pos, float(gl_PrimitiveID));
    o_id = vec4(float(object_id), 1.0, 0.0, 1.0);
}
