#version 330
// Upsampling a displayed picture (alpha 1) into the caller's viewport (adaptive resolution): one fetch,
// bilinear or nearest as the texture's filter says.
uniform sampler2D tex;
in vec2 uv;
out vec4 o;
void main() {
    o = texture(tex, uv);
}
