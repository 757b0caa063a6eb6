// Depth and stencil of a depth32float-stencil8 texture as colour, texel for texel, with a
// full-screen triangle: the stored float depth unchanged into r32float, the stencil value
// into r32uint (a copy of either aspect to a buffer is not available through wgpu-py).

@group(0) @binding(0) var depth_aspect: texture_depth_2d;
@group(0) @binding(1) var stencil_aspect: texture_2d<u32>;

struct Out {
    @location(0) depth: f32,
    @location(1) stencil: u32,
};

@fragment
fn fs_main(@builtin(position) frag: vec4<f32>) -> Out {
    let p = vec2<i32>(frag.xy);
    return Out(textureLoad(depth_aspect, p, 0), textureLoad(stencil_aspect, p, 0).r);
}
