#version 330 core
// Per-fragment Phong, vertex stage: pass the world-space position and normal on
// (the course's "position = gl_ModelViewMatrix * gl_Vertex; normal = gl_NormalMatrix * gl_Normal").
in vec4 in_position;   // object space
in vec3 in_normal;     // object space
in vec4 in_color;      // linear RGBA

uniform mat4 u_model;
uniform mat4 u_view;
uniform mat4 u_projection;
uniform mat3 u_normal_matrix;

smooth out vec3 position;   // world space
smooth out vec3 normal;     // world space, unit at the vertices (GL_NORMALIZE)
smooth out vec4 color;

void main(void) {
    vec4 world = u_model * in_position;
    position = world.xyz / world.w;
    normal = normalize(u_normal_matrix * in_normal);
    color = in_color;
    gl_Position = u_projection * u_view * world;
}
