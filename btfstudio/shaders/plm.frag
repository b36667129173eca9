#version 330
// One view of a reflectance model (LM, PLM or PLM-C) at one light, pixel by pixel: thesis eq. 8.13,
//   Y~ = M_c( rho * (D . u)^n ),
// with M_c the mapping polynomial of channel c (Chebyshev coefficients on x = 2 s - 1 of the sRGB-encoded
// value s = srgb(Y / white), clipped to [0, 1], decoded back to linear). The same arithmetic as
// core/reflectance/plm.py and lafortune.py, in float32.
//
// params: layers 2c = (rho, Dx, Dy, Dz), 2c + 1 = (n, -, -, -) of channel c, one texel per model pixel.
// The output is weighted (``weight``) so that three views can be blended additively (thesis 8.2.5).
uniform sampler2DArray params;
uniform vec3 light;
uniform float white;
uniform float weight;
uniform int K;              // coefficients per channel (0: no mapping, LM)
uniform int identity[3];    // 1: this channel's mapping is the identity (values pass through)
uniform float coef[48];     // [c * 16 + k], K <= 16
out vec4 colour;

const float EPS_S = 1e-9;

float lobe(vec4 a, float n) {
    float s = dot(a.yzw, light);
    if (s <= EPS_S) return 0.0;
    return a.x * exp(min(n * log(s), 80.0));
}

float encode(float v) {
    v = clamp(v / white, 0.0, 1.0);
    return v <= 0.0031308 ? v * 12.92 : 1.055 * pow(v, 1.0 / 2.4) - 0.055;
}

float decode(float y) {
    return (y <= 0.04045 ? y / 12.92 : pow((y + 0.055) / 1.055, 2.4)) * white;
}

float mapped(float v, int c) {
    if (K == 0 || identity[c] == 1) return v;
    float x = 2.0 * encode(v) - 1.0;
    float b1 = 0.0, b2 = 0.0;
    for (int k = K - 1; k >= 1; --k) {
        float t = 2.0 * x * b1 - b2 + coef[c * 16 + k];
        b2 = b1;
        b1 = t;
    }
    return decode(clamp(x * b1 - b2 + coef[c * 16], 0.0, 1.0));
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec3 rgb;
    for (int c = 0; c < 3; ++c) {
        vec4 a = texelFetch(params, ivec3(p, 2 * c), 0);
        float n = texelFetch(params, ivec3(p, 2 * c + 1), 0).x;
        rgb[c] = mapped(lobe(a, n), c);
    }
    colour = vec4(rgb * weight, 1.0);
}
