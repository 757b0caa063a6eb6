// Re-encode a float colour buffer texel for texel: DIRECTION 1 linear -> encoded,
// 0 encoded -> linear (alpha untouched).
uniform sampler2D u_source;
out vec4 frag_color;

void main() {
    vec4 c = texelFetch(u_source, ivec2(gl_FragCoord.xy), 0);
#if DIRECTION
    c.rgb = encode_rgb(c.rgb);
#else
    c.rgb = decode_rgb(c.rgb);
#endif
    frag_color = c;
}
