// The wgpu target's vertex and fragment stages, after lighting.wgsl and the constants
// MODEL, LIT_VERTEX, LIT_FRAGMENT, ENCODE_OUT; COLOR_Q and ATTR_Q are replaced by the
// interpolation attributes of the varyings (WGSL "perspective" is GL's smooth, "linear"
// its noperspective, "flat" keeps the provoking vertex's value: WebGPU's is the first).

struct VertexIn {
    @location(0) position: vec4<f32>,  // object space
    @location(1) normal: vec3<f32>,    // object space
    @location(2) color: vec4<f32>,     // linear RGBA
};

struct Varyings {
    @builtin(position) clip: vec4<f32>,
    @location(0) COLOR_Q color: vec4<f32>,       // per vertex: the front colour
    @location(1) COLOR_Q back_color: vec4<f32>,  // per vertex: the back colour (two-sided)
    @location(2) ATTR_Q world: vec3<f32>,
    @location(3) ATTR_Q normal: vec3<f32>,
};

@vertex
fn vs_main(vin: VertexIn) -> Varyings {
    var out: Varyings;
    out.clip = u.mvp * vin.position;
    let wp = u.model * vin.position;
    var w = wp.w;
    if (w == 0.0) { w = 1.0; }
    let world = wp.xyz / w;
    var normal = u.normal_matrix * vin.normal;
    if (MODEL != 0 && u.flags.z != 0) { normal = safe_normalize(normal); }  // GL_NORMALIZE
    out.color = vin.color;
    out.back_color = vin.color;
    if (LIT_VERTEX) {
        // Gouraud: both colours at the vertices, HDR there too; the fragment stage picks one
        // by the polygon's facing (GL 2.1 §2.14.1)
        out.color = apply_hdr(shade_side(world, normal, vin.color, true));
        out.back_color = apply_hdr(shade_side(world, normal, vin.color, false));
    }
    out.world = world;
    out.normal = normal;
    return out;
}

@fragment
fn fs_main(vin: Varyings, @builtin(front_facing) front_facing: bool) -> @location(0) vec4<f32> {
    var c = apply_hdr(vin.color);
    if (LIT_FRAGMENT) {
        c = apply_hdr(shade_side(vin.world, vin.normal, vin.color, front_facing));
    } else if (LIT_VERTEX) {
        c = select(vin.back_color, vin.color, front_facing);
    }
    if (ENCODE_OUT) { c = vec4<f32>(encode_rgb(c.rgb, u.counts.z, u.params.w), c.a); }
    return c;
}
