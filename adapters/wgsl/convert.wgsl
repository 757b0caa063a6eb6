// Re-encode a float colour texture texel for texel into another: DIRECTION 1 linear →
// encoded, 0 encoded → linear (alpha untouched), with the full-screen triangle of fullscreen.wgsl. Follows
// lighting.wgsl (encode_rgb, decode_rgb and the encoding in the uniforms).

@group(0) @binding(1) var source: texture_2d<f32>;

@fragment
fn fs_main(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let c = textureLoad(source, vec2<i32>(frag.xy), 0);
    if (DIRECTION) { return vec4<f32>(encode_rgb(c.rgb, u.counts.z, u.params.w), c.a); }
    return vec4<f32>(decode_rgb(c.rgb, u.counts.z, u.params.w), c.a);
}
