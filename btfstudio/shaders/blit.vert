#version 330
// A quad over the viewport with interpolated texture coordinates (a plain textured rectangle).
in vec2 in_p;
out vec2 uv;
void main() {
    uv = in_p;
    gl_Position = vec4(in_p * 2.0 - 1.0, 0.0, 1.0);
}
