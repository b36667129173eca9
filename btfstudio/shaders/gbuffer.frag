// The G-buffer of the interactive (deferred) path: the Frag of each covered fragment, exactly as
// frag_setup() gives it to a source's shade(), so that deferred_main.glsl shades each pixel once
// (a software rasteriser shades whole 4x4 blocks per triangle: at a reduced render scale, where a
// triangle covers a pixel or less, the forward pass would run the source's shader several times per pixel).
uniform float group_id;      // which shading pass owns the fragment (objects wearing one source: 0)
layout(location = 0) out vec4 g_v;    // view direction (tangent frame), light factor
layout(location = 1) out vec4 g_l;    // light direction (tangent frame), level of detail (log2 mm)
layout(location = 2) out vec4 g_uv;   // uv (mm), group, coverage
void main() {
    Frag F = frag_setup();
    g_v = vec4(F.v, F.att);
    g_l = vec4(F.l, F.lod_mm);
    g_uv = vec4(F.uv, group_id, 1.0);
}
