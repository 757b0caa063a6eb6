#version 330 core
// Per-fragment Phong with one classic mistake, for diagnosis to name
// (tests/test_diagnosis_validation.py): a directional light's l is taken as the way its
// light travels, the negation of u_light_dir (which already points towards the light), so
// surfaces facing the light come out dark and those facing away lit. The correct shader is
// examples/shaders/phong_per_fragment.frag; this one differs in one line, marked MISTAKE.
smooth in vec3 position;
smooth in vec3 normal;
smooth in vec4 color;

uniform vec3 u_eye;
uniform vec3 u_viewer_direction;
uniform int u_viewer_local;
uniform vec4 u_ambient_m, u_diffuse_m, u_specular_m;
uniform float u_shininess;
uniform int u_color_material;      // 5: ambient and diffuse follow the vertex colour, ...
uniform vec3 u_scene_ambient;
uniform int u_light_count;
uniform int u_light_type[8];       // 0 directional, 1 point, 2 spot
uniform vec3 u_light_dir[8];       // towards the light (directional lights)
uniform vec3 u_light_position[8];
uniform vec3 u_ambient_l[8], u_diffuse_l[8], u_specular_l[8];
uniform vec3 u_attenuation[8];     // k_c, k_l, k_q
uniform vec3 u_spot_dir[8];
uniform float u_spot_cos_cutoff[8], u_spot_exponent[8];
uniform int u_hdr_mode;            // 0 clamp, 1 divide by u_hdr_max then clamp, 2 none
uniform float u_hdr_max;

out vec4 frag_color;

float power(float x, float s) { return s == 0.0 ? 1.0 : (x <= 0.0 ? 0.0 : pow(x, s)); }

void main(void) {
    vec3 n = normalize(normal);
    vec3 v = u_viewer_local != 0 ? normalize(u_eye - position) : u_viewer_direction;
    vec4 A = u_ambient_m, D = u_diffuse_m, S = u_specular_m;
    if (u_color_material == 1 || u_color_material == 5) A = color;
    if (u_color_material == 2 || u_color_material == 5) D = color;
    if (u_color_material == 3) S = color;
    vec3 c = u_scene_ambient * A.rgb;
    for (int i = 0; i < u_light_count; ++i) {
        vec3 l = -u_light_dir[i];  // MISTAKE: the correct l is u_light_dir[i]
        float att = 1.0, spot = 1.0;
        if (u_light_type[i] != 0) {
            vec3 to_light = u_light_position[i] - position;
            float d = length(to_light);
            l = to_light / d;
            att = 1.0 / dot(u_attenuation[i], vec3(1.0, d, d * d));
        }
        if (u_light_type[i] == 2) {
            float cos_angle = dot(-l, u_spot_dir[i]);
            spot = cos_angle >= u_spot_cos_cutoff[i]
                 ? power(max(cos_angle, 0.0), u_spot_exponent[i]) : 0.0;
        }
        float lambert = clamp(dot(n, l), 0.0, 1.0);
        vec3 r = n * 2.0 * dot(n, l) - l;
        float phong = power(clamp(dot(r, v), 0.0, 1.0), u_shininess);
        c += u_ambient_l[i] * A.rgb
           + att * spot * (u_diffuse_l[i] * D.rgb * lambert + u_specular_l[i] * S.rgb * phong);
    }
    vec4 result = vec4(c, D.a);
    if (u_hdr_mode == 1 && u_hdr_max > 0.0) result.rgb /= u_hdr_max;
    frag_color = u_hdr_mode == 2 ? result : clamp(result, 0.0, 1.0);
}
