// The course lighting ("Let there be Light": ambient, diffuse and specular terms of the
// Phong model; Blinn-Phong; the OpenGL 2.1 fixed-function equation, GL 2.1 §2.14.1; and
// Lambert's physically based diffuse term) for the wgpu target, in world space: the same
// models as the reference (reference_impl/shade.py) and adapters/glsl/lighting.glsl, written
// once in WGSL. Prepended to builtin.wgsl after the constants MODEL (0 unlit, 1 phong,
// 2 blinn-phong, 3 gl-fixed-function, 4 lambert).

const MAX_LIGHTS: i32 = 8;
const PI: f32 = 3.14159265358979323846;

// One light, in vec4 slots (uniform arrays need 16-byte strides).
struct Light {
    kind: vec4<f32>,        // x: 0 directional, 1 point, 2 spot; y: spot model 0 GL, 1 Mitsuba
    spot: vec4<f32>,        // x: cos(cutoff), y: exponent, z: cutoff (deg), w: beam (deg)
    dir: vec4<f32>,         // directional: unit vector TOWARDS the light (l)
    position: vec4<f32>,    // point, spot: world position
    ambient: vec4<f32>,
    diffuse: vec4<f32>,
    specular: vec4<f32>,
    attenuation: vec4<f32>, // (k_c, k_l, k_q)
    spot_dir: vec4<f32>,    // spot axis, unit, the way the light travels
};

struct Material {
    ambient: vec4<f32>,
    diffuse: vec4<f32>,
    specular: vec4<f32>,
    emission: vec4<f32>,
    shininess: f32,
};

// The per-draw uniforms (docs/targets/wgpu.md): clip = mvp · x, where mvp = Z · P · V · M
// with Z the map of GL's clip z onto WebGPU's, z' = (z + w) / 2.
struct Uniforms {
    mvp: mat4x4<f32>,
    model: mat4x4<f32>,
    normal_matrix: mat3x3<f32>,   // inverse(M₃ₓ₃)ᵀ
    eye: vec4<f32>,               // camera position, world space
    viewer_direction: vec4<f32>,  // towards the infinite viewer, world space, unit
    front: array<vec4<f32>, 4>,   // a_m, d_m, s_m, e_m
    back: array<vec4<f32>, 4>,    // the back material (GL_BACK)
    scene_ambient: vec4<f32>,     // a_cs
    params: vec4<f32>,            // shininess, back shininess, HDR divisor, gamma
    flags: vec4<i32>,             // local viewer, two-sided, GL_NORMALIZE, colour material
    counts: vec4<i32>,            // light count, HDR mode, encoding
    lights: array<Light, 8>,
};

@group(0) @binding(0) var<uniform> u: Uniforms;

fn safe_normalize(v: vec3<f32>) -> vec3<f32> {
    let len = length(v);
    if (len > 0.0) { return v / len; }
    return vec3<f32>(0.0);
}

// x^s with 0^0 = 1 (NumPy's convention, the reference's), x >= 0
fn spow(x: f32, s: f32) -> f32 {
    if (s == 0.0) { return 1.0; }
    if (x <= 0.0) { return 0.0; }
    return pow(x, s);
}

// HDR: 0 clamp to [0, 1], 1 divide RGB by the scene's maximum then clamp, 2 none
fn apply_hdr(c_in: vec4<f32>) -> vec4<f32> {
    var c = c_in;
    if (u.counts.y == 2) { return c; }
    if (u.counts.y == 1 && u.params.z > 0.0) { c = vec4<f32>(c.rgb / u.params.z, c.a); }
    return clamp(c, vec4<f32>(0.0), vec4<f32>(1.0));
}

// sRGB's piecewise curve (IEC 61966-2-1), odd-extended to negative values
fn srgb_encode1(v: f32) -> f32 {
    let a = abs(v);
    var e = 12.92 * a;
    if (a > 0.0031308) { e = 1.055 * pow(a, 1.0 / 2.4) - 0.055; }
    return sign(v) * e;
}

fn srgb_decode1(v: f32) -> f32 {
    let a = abs(v);
    var d = a / 12.92;
    if (a > 0.04045) { d = pow((a + 0.055) / 1.055, 2.4); }
    return sign(v) * d;
}

// encoding: 1 sRGB, 2 gamma (c^(1/γ), odd-extended), else linear
fn encode_rgb(c: vec3<f32>, encoding: i32, gamma: f32) -> vec3<f32> {
    if (encoding == 1) { return vec3<f32>(srgb_encode1(c.r), srgb_encode1(c.g), srgb_encode1(c.b)); }
    if (encoding == 2) { return sign(c) * pow(abs(c), vec3<f32>(1.0 / gamma)); }
    return c;
}

fn decode_rgb(c: vec3<f32>, encoding: i32, gamma: f32) -> vec3<f32> {
    if (encoding == 1) { return vec3<f32>(srgb_decode1(c.r), srgb_decode1(c.g), srgb_decode1(c.b)); }
    if (encoding == 2) { return sign(c) * pow(abs(c), vec3<f32>(gamma)); }
    return c;
}

fn front_material() -> Material {
    return Material(u.front[0], u.front[1], u.front[2], u.front[3], u.params.x);
}

fn back_material() -> Material {
    return Material(u.back[0], u.back[1], u.back[2], u.back[3], u.params.y);
}

// The direction l towards light i from p, and its attenuation times its spot factor:
// 1/(k_c + k_l d + k_q d²) for point and spot lights; a GL spot (cos θ)^exponent inside the
// cut-off, a Mitsuba spot the linear falloff from the beam width to the cut-off.
fn light_at(i: i32, p: vec3<f32>) -> vec4<f32> {
    let li = u.lights[i];
    if (li.kind.x == 0.0) { return vec4<f32>(li.dir.xyz, 1.0); }
    let to_light = li.position.xyz - p;
    let d = length(to_light);
    let l = safe_normalize(to_light);
    let k = li.attenuation.xyz;
    let att = 1.0 / (k.x + k.y * d + k.z * d * d);
    var spot = 1.0;
    if (li.kind.x == 2.0) {
        let c = dot(-l, li.spot_dir.xyz);
        if (li.kind.y == 0.0) {
            spot = select(0.0, spow(max(c, 0.0), li.spot.y), c >= li.spot.x);
        } else {
            let theta = degrees(acos(clamp(c, -1.0, 1.0)));
            spot = clamp((li.spot.z - theta) / (li.spot.z - li.spot.w), 0.0, 1.0);
        }
    }
    return vec4<f32>(l, att * spot);
}

// One light's contribution with l and f = attenuation · spot (light_at). Phong: r = 2(n·l)n − l,
// s = (r·v)^shininess; Blinn-Phong: h = normalize(l + v), s = (n·h)^shininess; the GL 2.1
// equation scales its ambient term by f too and has no specular term where n·l ≤ 0;
// Lambert: d_m/π · L · f · max(n·l, 0).
fn light_term(i: i32, n: vec3<f32>, v: vec3<f32>, lf: vec4<f32>, A: vec3<f32>, D: vec3<f32>,
              S: vec3<f32>, shininess: f32) -> vec3<f32> {
    let li = u.lights[i];
    let l = lf.xyz;
    let f = lf.w;
    let nl = dot(n, l);
    let diffuse = max(nl, 0.0);
    if (MODEL == 4) { return D / PI * li.diffuse.xyz * f * diffuse; }
    if (MODEL == 3) {
        let h = safe_normalize(l + v);
        let spec = select(0.0, spow(max(dot(n, h), 0.0), shininess), nl > 0.0);
        return f * (li.ambient.xyz * A + li.diffuse.xyz * D * diffuse + li.specular.xyz * S * spec);
    }
    var spec: f32;
    if (MODEL == 2) {
        spec = spow(max(dot(n, safe_normalize(l + v)), 0.0), shininess);
    } else {
        let r = 2.0 * nl * n - l;
        spec = spow(max(dot(r, v), 0.0), shininess);
    }
    return li.ambient.xyz * A + f * (li.diffuse.xyz * D * diffuse + li.specular.xyz * S * spec);
}

// The colour at p with normal `normal` (renormalised under GL_NORMALIZE, else used with its
// length), the vertex colour `color` standing in for the material colour colour-material
// names: the scene's ambient term (plus the emission for the GL equation) and every light's.
fn shade_material(p: vec3<f32>, normal: vec3<f32>, color: vec4<f32>, m: Material) -> vec4<f32> {
    var n = normal;
    if (u.flags.z != 0) { n = safe_normalize(normal); }
    var v = u.viewer_direction.xyz;
    if (u.flags.x != 0) { v = safe_normalize(u.eye.xyz - p); }
    let cm = u.flags.w;
    var A = m.ambient;
    var D = m.diffuse;
    var S = m.specular;
    var E = m.emission;
    if (cm == 1 || cm == 5) { A = color; }
    if (cm == 2 || cm == 5) { D = color; }
    if (cm == 3) { S = color; }
    if (cm == 4) { E = color; }
    var rgb = u.scene_ambient.xyz * A.rgb;
    if (MODEL == 4) { rgb = u.scene_ambient.xyz * D.rgb; }
    if (MODEL == 3) { rgb = E.rgb + u.scene_ambient.xyz * A.rgb; }
    for (var i = 0; i < u.counts.x; i = i + 1) {
        rgb = rgb + light_term(i, n, v, light_at(i, p), A.rgb, D.rgb, S.rgb, m.shininess);
    }
    return vec4<f32>(rgb, D.a);
}

// One side of a polygon (GL 2.1 §2.14.1): under two-sided lighting a back-facing one is lit
// with the reversed normal −n and the back material; otherwise as the front.
fn shade_side(p: vec3<f32>, normal: vec3<f32>, color: vec4<f32>, front_facing: bool) -> vec4<f32> {
    if (front_facing || u.flags.y == 0) { return shade_material(p, normal, color, front_material()); }
    return shade_material(p, -normal, color, back_material());
}
