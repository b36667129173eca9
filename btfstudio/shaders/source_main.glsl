// main() of every source: linear radiance = shade(F) × light factor; alpha marks coverage.
layout(location = 0) out vec4 o_colour;
void main() {
    Frag F = frag_setup();
    vec3 c = F.att > 0.0 ? shade(F) * F.att : vec3(0.0);
    o_colour = vec4(c, 1.0);
}
