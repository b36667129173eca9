// Frames (linear radiance, alpha = coverage) to the screen, at the frame's own resolution:
//   MODE 0: exposure and sRGB encoding;
//   MODE 1: a split screen between two frames at x = split;
//   MODE 2: the difference |a - b| x gain of the two display-encoded frames through a colour map where
//           both are covered, with a colour bar at the right edge.
// One program per mode: a SIMD renderer (llvmpipe) would run every branch of a runtime switch.
uniform sampler2D tex_a;
uniform sampler2D tex_b;
uniform sampler2D cmap;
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
    ivec2 px = ivec2(gl_FragCoord.xy - vp.xy);
    vec4 a = texelFetch(tex_a, px, 0);
#if MODE == 0
    o = vec4(a.a > 0.5 ? enc(a.rgb * scale) : bg, 1.0);
#elif MODE == 1
    vec4 c = (float(px.x) + 0.5) < split * vp.z ? a : texelFetch(tex_b, px, 0);
    o = vec4(c.a > 0.5 ? enc(c.rgb * scale) : bg, 1.0);
    if (abs(gl_FragCoord.x - (vp.x + split * vp.z)) < 1.0) o = vec4(1.0);
#else
    vec4 b = texelFetch(tex_b, px, 0);
    vec3 d3 = abs(enc(a.rgb * scale) - enc(b.rgb * scale));
    float d = max(d3.r, max(d3.g, d3.b)) * gain;
    o = (a.a > 0.5 && b.a > 0.5) ? vec4(texture(cmap, vec2(clamp(d, 0.0, 1.0), 0.5)).rgb, 1.0) : vec4(bg, 1.0);
    if (colorbar == 1 && gl_FragCoord.x > vp.x + vp.z - 14.0) {
        float y = (gl_FragCoord.y - vp.y) / vp.w;
        o = (gl_FragCoord.x < vp.x + vp.z - 12.0) ? vec4(1.0) : vec4(texture(cmap, vec2(y, 0.5)).rgb, 1.0);
    }
#endif
}
