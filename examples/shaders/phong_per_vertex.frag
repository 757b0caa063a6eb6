#version 330 core
// Per-vertex (Gouraud) Phong, fragment stage: the interpolated colour as it is.
smooth in vec4 vertex_color;
out vec4 frag_color;

void main(void) {
    frag_color = vertex_color;
}
