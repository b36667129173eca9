#version 330
// Frames (linear radiance, alpha = coverage) to the screen: exposure and sRGB encoding (mode 0), a
// split screen between two frames at x = split (mode 1), or the difference |a - b| x gain of the two
// display-encoded frames through a colour map where both are covered (mode 2), with a colour bar.
uniform sampler2D tex_a;
uniform sampler2D tex_b;
uniform sampler2D cmap;
uniform int mode;
uniform float split;
uniform float gain;
uniform float scale;       // 2^exposure
uniform vec3 bg;           // background, display-encoded
uniform vec4 vp;           // viewport x, y, width, height
uniform int colorbar;
out vec4 o;

vec3 enc(vec3 v) {
    v = clamp(v, 0.0, 1.0);
    return mix(v * 12.92, 1.055 * pow(v, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, v));
}

void main() {
    vec2 uv = (gl_FragCoord.xy - vp.xy) / vp.zw;
    vec4 a = texture(tex_a, uv);
    if (mode == 0) {
        o = vec4(a.a > 0.5 ? enc(a.rgb * scale) : bg, 1.0);
    } else if (mode == 1) {
        vec4 c = uv.x < split ? a : texture(tex_b, uv);
        o = vec4(c.a > 0.5 ? enc(c.rgb * scale) : bg, 1.0);
        if (abs(gl_FragCoord.x - (vp.x + split * vp.z)) < 1.0) o = vec4(1.0);
    } else {
        vec4 b = texture(tex_b, uv);
        if (a.a > 0.5 && b.a > 0.5) {
            vec3 d3 = abs(enc(a.rgb * scale) - enc(b.rgb * scale));
            float d = max(d3.r, max(d3.g, d3.b)) * gain;
            o = vec4(texture(cmap, vec2(clamp(d, 0.0, 1.0), 0.5)).rgb, 1.0);
        } else {
            o = vec4(bg, 1.0);
        }
        if (colorbar == 1 && gl_FragCoord.x > vp.x + vp.z - 14.0) {
            o = (gl_FragCoord.x < vp.x + vp.z - 12.0) ? vec4(1.0) : vec4(texture(cmap, vec2(uv.y, 0.5)).rgb, 1.0);
        }
    }
}
