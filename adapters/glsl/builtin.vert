// The moderngl target's vertex shader. Defines (prepended): MODEL (when lit), LIT_VERTEX,
// LIT_FRAGMENT, COLOR_Q and ATTR_Q (interpolation qualifiers of the varyings).
in vec4 in_position;   // object space
in vec3 in_normal;     // object space
in vec4 in_color;      // linear RGBA

uniform float u_point_size;

COLOR_Q out vec4 v_color;       // per vertex: the front colour
COLOR_Q out vec4 v_back_color;  // per vertex: the back colour (two-sided lighting)
ATTR_Q out vec3 v_world;
ATTR_Q out vec3 v_normal;

void main() {
    gl_Position = u_mvp * in_position;
    gl_PointSize = u_point_size;
    vec4 wp = u_model * in_position;
    vec3 world = wp.xyz / (wp.w != 0.0 ? wp.w : 1.0);
    vec3 normal = u_normal_matrix * in_normal;
#if defined(MODEL)
    if (u_normalize != 0) normal = safe_normalize(normal);  // GL_NORMALIZE: at the vertex too
#endif
#if LIT_VERTEX
    // Gouraud: both colours at the vertices, HDR there too; the fragment shader picks one
    // by the polygon's facing (GL 2.1 §2.14.1)
    v_color = apply_hdr(shade_side(world, normal, in_color, true));
    v_back_color = apply_hdr(shade_side(world, normal, in_color, false));
#else
    v_color = in_color;
    v_back_color = in_color;
#endif
    v_world = world;
    v_normal = normal;
}
