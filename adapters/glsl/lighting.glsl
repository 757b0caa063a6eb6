// The uniforms of the shader interface (docs/shaders.md) and the lighting models of the
// reference (reference_impl/shade.py), in world space. Prepended to both built-in stages.

const int MAX_LIGHTS = 8;
const float PI = 3.14159265358979323846;

// Transforms: clip = u_projection * u_view * u_model * x (u_mvp is that product, computed
// once in double precision); normals are carried by u_normal_matrix = inverse(M3x3)^T.
uniform mat4 u_model;
uniform mat4 u_view;
uniform mat4 u_projection;
uniform mat4 u_mvp;
uniform mat3 u_normal_matrix;
uniform vec3 u_eye;               // camera position, world space
uniform vec3 u_viewer_direction;  // towards the infinite viewer, world space, unit
uniform int u_viewer_local;       // 1: v = normalize(u_eye - p) (GL_LIGHT_MODEL_LOCAL_VIEWER)

// Material (GL names: a_m, d_m, s_m, e_m, shininess)
uniform vec4 u_ambient_m;
uniform vec4 u_diffuse_m;
uniform vec4 u_specular_m;
uniform vec4 u_emission_m;
uniform float u_shininess;
// The back material (GL_BACK), used for back-facing polygons when u_two_sided is 1
uniform vec4 u_back_ambient;
uniform vec4 u_back_diffuse;
uniform vec4 u_back_specular;
uniform vec4 u_back_emission;
uniform float u_back_shininess;
// GL_LIGHT_MODEL_TWO_SIDE (GL 2.1 §2.14.1): 1, a back-facing polygon is lit with -n and
// the back material; 0, every polygon with n and the front material
uniform int u_two_sided;
// GL_NORMALIZE: 1, normals are renormalised before lighting; 0, used with their length
uniform int u_normalize;
// 0 none, 1 ambient, 2 diffuse, 3 specular, 4 emission, 5 ambient_and_diffuse
uniform int u_color_material;
uniform vec3 u_scene_ambient;     // a_cs

// Lights (the first u_light_count entries are used)
uniform int u_light_count;
uniform int u_light_type[MAX_LIGHTS];        // 0 directional, 1 point, 2 spot
uniform vec3 u_light_dir[MAX_LIGHTS];        // directional: unit vector TOWARDS the light (l)
uniform vec3 u_light_position[MAX_LIGHTS];   // point, spot: world position
uniform vec3 u_ambient_l[MAX_LIGHTS];
uniform vec3 u_diffuse_l[MAX_LIGHTS];
uniform vec3 u_specular_l[MAX_LIGHTS];
uniform vec3 u_attenuation[MAX_LIGHTS];      // (k_c, k_l, k_q)
uniform vec3 u_spot_dir[MAX_LIGHTS];         // spot axis, unit, the way the light travels
uniform int u_spot_model[MAX_LIGHTS];        // 0 GL (cutoff, exponent), 1 Mitsuba (beam)
uniform float u_spot_cos_cutoff[MAX_LIGHTS];
uniform float u_spot_exponent[MAX_LIGHTS];
uniform float u_spot_cutoff_deg[MAX_LIGHTS];
uniform float u_spot_beam_deg[MAX_LIGHTS];

// HDR: 0 clamp to [0, 1], 1 divide RGB by u_hdr_max then clamp, 2 none
uniform int u_hdr_mode;
uniform float u_hdr_max;

// Output encoding for shaders that write encoded values: 0 linear, 1 sRGB, 2 gamma
uniform int u_encoding;
uniform float u_gamma;

vec3 safe_normalize(vec3 v) {
    float len = length(v);
    return len > 0.0 ? v / len : vec3(0.0);
}

// x^s with 0^0 = 1 (NumPy's convention, the reference's), x >= 0
float spow(float x, float s) {
    if (s == 0.0) return 1.0;
    return x <= 0.0 ? 0.0 : pow(x, s);
}

vec4 apply_hdr(vec4 c) {
    if (u_hdr_mode == 0) return clamp(c, 0.0, 1.0);
    if (u_hdr_mode == 1) {
        if (u_hdr_max > 0.0) c.rgb = c.rgb / u_hdr_max;
        return clamp(c, 0.0, 1.0);
    }
    return c;
}

float srgb_encode1(float v) {
    float a = abs(v);
    float e = a <= 0.0031308 ? 12.92 * a : 1.055 * pow(a, 1.0 / 2.4) - 0.055;
    return sign(v) * e;
}

float srgb_decode1(float v) {
    float a = abs(v);
    float d = a <= 0.04045 ? a / 12.92 : pow((a + 0.055) / 1.055, 2.4);
    return sign(v) * d;
}

vec3 encode_rgb(vec3 c) {
    if (u_encoding == 1) return vec3(srgb_encode1(c.r), srgb_encode1(c.g), srgb_encode1(c.b));
    if (u_encoding == 2) return sign(c) * pow(abs(c), vec3(1.0 / u_gamma));
    return c;
}

vec3 decode_rgb(vec3 c) {
    if (u_encoding == 1) return vec3(srgb_decode1(c.r), srgb_decode1(c.g), srgb_decode1(c.b));
    if (u_encoding == 2) return sign(c) * pow(abs(c), vec3(u_gamma));
    return c;
}

#ifdef MODEL
struct Material {
    vec4 ambient, diffuse, specular, emission;
    float shininess;
};

Material front_material() {
    return Material(u_ambient_m, u_diffuse_m, u_specular_m, u_emission_m, u_shininess);
}

Material back_material() {
    return Material(u_back_ambient, u_back_diffuse, u_back_specular, u_back_emission,
                    u_back_shininess);
}

// MODEL: 1 phong, 2 blinn-phong, 3 gl-fixed-function, 4 lambert. The normal is
// renormalised when u_normalize is 1 (GL_NORMALIZE), else used with its length.
vec4 shade_material(vec3 p, vec3 normal, vec4 color, Material m) {
    vec3 n = u_normalize != 0 ? safe_normalize(normal) : normal;
    vec3 v = u_viewer_local != 0 ? safe_normalize(u_eye - p) : u_viewer_direction;
    vec4 A = m.ambient, D = m.diffuse, S = m.specular, E = m.emission;
    float shininess = m.shininess;
    if (u_color_material == 1 || u_color_material == 5) A = color;
    if (u_color_material == 2 || u_color_material == 5) D = color;
    if (u_color_material == 3) S = color;
    if (u_color_material == 4) E = color;
#if MODEL == 4
    vec3 rgb = u_scene_ambient * D.rgb;
#elif MODEL == 3
    vec3 rgb = E.rgb + u_scene_ambient * A.rgb;
#else
    vec3 rgb = u_scene_ambient * A.rgb;
#endif
    for (int i = 0; i < u_light_count; ++i) {
        vec3 l;
        float att = 1.0;
        if (u_light_type[i] == 0) {
            l = u_light_dir[i];
        } else {
            vec3 to_light = u_light_position[i] - p;
            float d = length(to_light);
            l = safe_normalize(to_light);
            vec3 k = u_attenuation[i];
            att = 1.0 / (k.x + k.y * d + k.z * d * d);
        }
        float spot = 1.0;
        if (u_light_type[i] == 2) {
            float c = dot(-l, u_spot_dir[i]);
            if (u_spot_model[i] == 0) {
                spot = c >= u_spot_cos_cutoff[i] ? spow(max(c, 0.0), u_spot_exponent[i]) : 0.0;
            } else {
                float theta = degrees(acos(clamp(c, -1.0, 1.0)));
                spot = clamp((u_spot_cutoff_deg[i] - theta)
                             / (u_spot_cutoff_deg[i] - u_spot_beam_deg[i]), 0.0, 1.0);
            }
        }
        float f = att * spot;
        float nl = dot(n, l);
        float diffuse = max(nl, 0.0);
#if MODEL == 4
        rgb += D.rgb / PI * u_diffuse_l[i] * f * diffuse;
#elif MODEL == 3
        vec3 h = safe_normalize(l + v);
        float spec = nl > 0.0 ? spow(max(dot(n, h), 0.0), shininess) : 0.0;
        rgb += f * (u_ambient_l[i] * A.rgb + u_diffuse_l[i] * D.rgb * diffuse
                    + u_specular_l[i] * S.rgb * spec);
#else
#if MODEL == 2
        float spec = spow(max(dot(n, safe_normalize(l + v)), 0.0), shininess);
#else
        vec3 r = 2.0 * nl * n - l;
        float spec = spow(max(dot(r, v), 0.0), shininess);
#endif
        rgb += u_ambient_l[i] * A.rgb + f * (u_diffuse_l[i] * D.rgb * diffuse
                                             + u_specular_l[i] * S.rgb * spec);
#endif
    }
    return vec4(rgb, D.a);
}

// The front side: normal n, the front material (every polygon under one-sided lighting,
// and every point and line).
vec4 shade(vec3 p, vec3 normal, vec4 color) {
    return shade_material(p, normal, color, front_material());
}

// One side of a polygon (GL 2.1 §2.14.1): with u_two_sided, a back-facing one
// (front_facing false) is lit with the reversed normal -n and the back material;
// otherwise as the front.
vec4 shade_side(vec3 p, vec3 normal, vec4 color, bool front_facing) {
    if (front_facing || u_two_sided == 0) return shade(p, normal, color);
    return shade_material(p, -normal, color, back_material());
}
#endif
