// A full-screen triangle: vertices (−1, −1), (3, −1), (−1, 3) cover NDC [−1, 1]² once.
// Appended to the texel-for-texel passes (convert.wgsl, readout.wgsl).

@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let x = select(-1.0, 3.0, i == 1u);
    let y = select(-1.0, 3.0, i == 2u);
    return vec4<f32>(x, y, 0.0, 1.0);
}
