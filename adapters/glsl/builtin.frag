// The moderngl target's fragment shader (see builtin.vert for the defines); ENCODE_OUT 1
// writes encoded values (a draw that blends in encoded space). gl_FrontFacing chooses the
// side of two-sided lighting (true for points and lines).
COLOR_Q in vec4 v_color;
COLOR_Q in vec4 v_back_color;
ATTR_Q in vec3 v_world;
ATTR_Q in vec3 v_normal;

out vec4 frag_color;

void main() {
#if LIT_FRAGMENT
    vec4 c = apply_hdr(shade_side(v_world, v_normal, v_color, gl_FrontFacing));
#elif LIT_VERTEX
    vec4 c = gl_FrontFacing ? v_color : v_back_color;
#else
    vec4 c = apply_hdr(v_color);
#endif
#if ENCODE_OUT
    c.rgb = encode_rgb(c.rgb);
#endif
    frag_color = c;
}
