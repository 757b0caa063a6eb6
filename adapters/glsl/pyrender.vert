// The pyrender target's vertex shader, in pyrender's attribute layout; lighting.glsl is
// prepended. Defines: MODEL (when lit), PER_VERTEX, COLOR_INTERP and GEOM_INTERP
// (interpolation qualifiers), the attribute locations *_LOC.
layout(location = 0) in vec3 position;
layout(location = NORMAL_LOC) in vec3 normal;
layout(location = TEXCOORD_0_LOC) in vec2 texcoord_0;  // (w, draw-order base)
layout(location = TEXCOORD_1_LOC) in vec2 texcoord_1;  // (point size, light per fragment)
layout(location = COLOR_0_LOC) in vec4 color_0;
layout(location = INST_M_LOC) in mat4 inst_m;

uniform mat4 M;  // the node's pose (identity here); inst_m is the draw's model matrix
uniform mat4 V;
uniform mat4 P;

COLOR_INTERP out vec4 v_color;       // per vertex: the front colour
COLOR_INTERP out vec4 v_back_color;  // per vertex: the back colour (two-sided lighting)
GEOM_INTERP out vec3 v_world;
GEOM_INTERP out vec3 v_normal;
flat out float v_order;
flat out float v_per_fragment;

void main() {
    mat4 model = M * inst_m;
    vec4 world_h = model * vec4(position, texcoord_0.x);
    float w = world_h.w != 0.0 ? world_h.w : 1.0;
    v_world = world_h.xyz / w;
    v_normal = transpose(inverse(mat3(model))) * normal;  // the normal matrix (M^-1)^T
#if defined(MODEL)
    if (u_normalize != 0) v_normal = safe_normalize(v_normal);  // GL_NORMALIZE: at the vertex too
#endif
    gl_Position = P * (V * world_h);
    gl_PointSize = texcoord_1.x;
    v_order = texcoord_0.y;
    v_per_fragment = texcoord_1.y;
    vec4 c = color_0, back = color_0;
#if defined(MODEL) && PER_VERTEX
    if (texcoord_1.y < 0.5) {  // Gouraud: both sides at the vertices (GL 2.1 §2.14.1)
        c = apply_hdr(shade_side(v_world, v_normal, color_0, true));
        back = apply_hdr(shade_side(v_world, v_normal, color_0, false));
    }
#endif
    v_color = c;
    v_back_color = back;
}
