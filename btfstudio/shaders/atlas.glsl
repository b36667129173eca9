// Pages of a mip-mapped atlas (render/textures.py): every page is periodic and carries a wrap-around
// border of 2^maxlod texels, so wrapping the coordinate into the page and sampling with an explicit
// level of detail equals GL_REPEAT + GL_LINEAR_MIPMAP_LINEAR on a texture of its own.
//   g0 = (columns, pitch x, pitch y, border), g1 = (page width, page height, 1/atlas width, 1/atlas height)
//   st: level-0 texel coordinates inside the page (continuous, any range); lod: level of detail.
vec4 atlas_lod(sampler2D tex, vec4 g0, vec4 g1, float maxlod, float page, vec2 st, float lod) {
    vec2 f = st - g1.xy * floor(st / g1.xy);
    float row = floor((page + 0.5) / g0.x);
    float col = page - row * g0.x;
    vec2 tc = (vec2(col * g0.y, row * g0.z) + g0.w + f) * g1.zw;
    return textureLod(tex, tc, clamp(lod, 0.0, maxlod));
}
