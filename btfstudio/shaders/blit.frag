#version 330
// Upsampling a displayed picture into the caller's viewport (adaptive resolution): one bilinear fetch.
uniform sampler2D tex;
uniform vec4 vp;
out vec4 o;
void main() {
    o = vec4(texture(tex, (gl_FragCoord.xy - vp.xy) / vp.zw).rgb, 1.0);
}
