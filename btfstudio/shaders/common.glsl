// Per-fragment local angles (thesis 4.1, per fragment instead of per polygon): the view and light
// directions in the texture frame rebuilt from the interpolated normal and tangent, as
// core.geometry.tangent_frames / frame_angles do on the CPU.
// DEFERRED (the interactive path, renderer.draw with scale < 1): the fragment data come from the
// G-buffer (gbuffer.frag, read in deferred_main.glsl), so the varyings and frag_setup are left out.
#ifndef DEFERRED
in vec3 w_pos;
in vec3 w_nrm;
in vec4 w_tan;
in vec2 v_uv;
#endif
uniform vec3 cam_pos;
uniform vec3 cam_back;          // unit vector towards the camera (orthographic view direction)
uniform int cam_ortho;
uniform vec3 light_vec;         // position (point light) or unit direction (directional)
uniform int light_directional;
uniform float light_intensity;
uniform float light_ref;        // distance at which a point light's factor equals its intensity

const float PI = 3.141592653589793;
const float HALF_PI = 1.5707963267948966;

struct Frag {
    vec3 v;        // unit view direction in the tangent frame (x = tangent, y = bitangent, z = normal)
    vec3 l;        // unit light direction in the tangent frame
    vec2 uv;       // mm of the sample
    float lod_mm;  // log2 of the pixel footprint in mm (GL's rho, before the texture's texels per mm)
    float att;     // light factor: intensity (× (ref/r)^2 for a point light), 0 below the horizon
};

#ifndef DEFERRED
Frag frag_setup() {
    Frag F;
    vec3 n = normalize(w_nrm);
    vec3 t = normalize(w_tan.xyz - dot(w_tan.xyz, n) * n);
    vec3 b = (w_tan.w < 0.0 ? -1.0 : 1.0) * cross(n, t);
    vec3 v = cam_ortho == 1 ? cam_back : normalize(cam_pos - w_pos);
    vec3 l;
    float att = light_intensity;
    if (light_directional == 1) {
        l = light_vec;
    } else {
        vec3 d = light_vec - w_pos;
        float r = length(d);
        l = d / r;
        att *= (light_ref / r) * (light_ref / r);
    }
    F.v = vec3(dot(v, t), dot(v, b), dot(v, n));
    F.l = vec3(dot(l, t), dot(l, b), dot(l, n));
    if (F.l.z <= 0.0) att = 0.0;
    F.att = att;
    F.uv = v_uv;
    vec2 dx = dFdx(v_uv);
    vec2 dy = dFdy(v_uv);
    F.lod_mm = 0.5 * log2(max(max(dot(dx, dx), dot(dy, dy)), 1e-30));
    return F;
}
#endif

vec2 sph(vec3 d) {
    float r = length(d.xy);
    float th = atan(r, d.z);
    float ph = r > 0.0 ? atan(d.y, d.x) : 0.0;
    if (ph < 0.0) ph += 2.0 * PI;
    return vec2(th, ph);
}

vec3 srgb_encode(vec3 v) {
    v = clamp(v, 0.0, 1.0);
    return mix(v * 12.92, 1.055 * pow(v, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, v));
}
