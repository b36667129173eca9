// The scene's vertex stage (shared by every source and by the fragment-data pass, so that their
// rasterisation and interpolants are identical). World space in mm; uv in mm of the sample.
in vec3 in_pos;
in vec3 in_nrm;
in vec4 in_tan;
in vec2 in_uv;
uniform mat4 model;
uniform mat3 model_n;      // inverse transpose of model's 3x3
uniform mat4 view_proj;
out vec3 w_pos;
out vec3 w_nrm;
out vec4 w_tan;
out vec2 v_uv;
#ifdef DISPLACE
// displacement mapping (thesis 4.3.2): vertices move along the normal by the relief height
uniform sampler2D relief_tex;
uniform vec4 relief_g0;
uniform vec4 relief_g1;
uniform float relief_maxlod;
uniform float relief_texels_per_mm;
uniform float displace_mm;   // mm per height unit (height units are relief texels) times strength
#endif
void main() {
    vec4 p = model * vec4(in_pos, 1.0);
    w_nrm = model_n * in_nrm;
    w_tan = vec4(mat3(model) * in_tan.xyz, in_tan.w);
    v_uv = in_uv;
#ifdef DISPLACE
    float h = atlas_lod(relief_tex, relief_g0, relief_g1, relief_maxlod, 0.0, in_uv * relief_texels_per_mm, 0.0).w;
    p.xyz += normalize(w_nrm) * (h * displace_mm);
#endif
    w_pos = p.xyz;
    gl_Position = view_proj * p;
}
