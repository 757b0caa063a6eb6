// The pyrender target's fragment shader (see pyrender.vert); DEPTH_ORDER 1 writes
// gl_FragDepth strictly decreasing in draw and primitive order (ORDER_STEP_LOG2).
COLOR_INTERP in vec4 v_color;
COLOR_INTERP in vec4 v_back_color;
GEOM_INTERP in vec3 v_world;
GEOM_INTERP in vec3 v_normal;
flat in float v_order;
flat in float v_per_fragment;

out vec4 frag_color;

void main() {
    vec4 c = gl_FrontFacing ? v_color : v_back_color;  // true for points and lines
#if !defined(MODEL)
    c = apply_hdr(v_color);
#elif PER_VERTEX
    if (v_per_fragment > 0.5) c = apply_hdr(shade_side(v_world, v_normal, v_color,
                                                       gl_FrontFacing));
#else
    c = apply_hdr(shade_side(v_world, v_normal, v_color, gl_FrontFacing));
#endif
    frag_color = vec4(encode_rgb(c.rgb), c.a);  // pyrender has no sRGB framebuffer
#if DEPTH_ORDER
    // the depth test is off in the case: every fragment must pass pyrender's GL_LESS
    gl_FragDepth = 1.0 - (v_order + float(gl_PrimitiveID) + 1.0) * exp2(-float(ORDER_STEP_LOG2));
#endif
}
