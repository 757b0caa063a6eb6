"""The whole reference pipeline: a case in, a :class:`ReferenceFrame` out.

For every draw (mesh), in order:

1. vertex transform (:mod:`.transform`) — world position ``M·x``, world normal
   ``(M⁻¹)ᵀ·n``, clip position ``P·V·M·x``; per-vertex lighting happens here;
2. culling and clipping (:mod:`.clip`), then perspective division and the viewport;
3. rasterization (:mod:`.raster`) on the snapped window coordinates, back-face culling on
   their exact signed area;
4. attribute interpolation and fragment shading (:mod:`.shade`);
5. visibility tests and blending (:mod:`.visibility`) into buffers that store what the
   output says (:mod:`.color`).

The frame comes back with row 0 at the *top* (window space has row 0 at the bottom), with
per-pixel coverage classes and tolerance intervals (:mod:`.precision`).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from renderconf.model.case import Case
from renderconf.model.frame import MAY, MUST, MUST_NOT, ReferenceFrame
from renderconf.model.scene import Draw, Scene, resolve
from renderconf.reference_impl import clip, precision, raster, shade, transform
from renderconf.reference_impl.raster import Precision
from renderconf.reference_impl.visibility import DrawState, Framebuffer, write_fragments

Array = np.ndarray

# Columns of the per-vertex attribute array that the clipper and interpolators carry.
CLIP = slice(0, 4)
COLOR = slice(4, 8)
WORLD = slice(8, 11)
NORMAL = slice(11, 14)
N_ATTR = 14


@dataclass(frozen=True)
class Settings:
    """How the reference itself rasterizes (GL's defaults)."""

    subpixel_bits: int = raster.DEFAULT_SUBPIXEL_BITS
    tie_rule: str = raster.DEFAULT_TIE_RULE


def _vertex_stage(scene: Scene, draw: Draw, hdr_max: float) -> Array:
    """Per-vertex attributes: clip position, colour, world position and normal. With
    per-vertex (Gouraud) lighting the colour is already the lit, HDR-corrected colour."""
    world_h = draw.positions @ draw.model.T
    w = np.where(world_h[:, 3:4] != 0, world_h[:, 3:4], 1.0)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        world = world_h[:, :3] / w  # points at infinity stay infinite
    normals = (draw.normals @ transform.normal_matrix(draw.model).T
               if draw.normals is not None else np.zeros((len(world), 3)))
    mvp = transform.model_view_projection(scene.projection, scene.view, draw.model)
    attrs = np.empty((len(world), N_ATTR))
    attrs[:, CLIP] = transform.to_clip(draw.positions, mvp)
    attrs[:, COLOR] = draw.colors
    attrs[:, WORLD] = world
    attrs[:, NORMAL] = normals
    sh = scene.shading
    if sh.model != "unlit" and sh.frequency == "per-vertex" and draw.primitive == "triangles":
        lit = shade.shade(sh.model, world, normals, draw.colors, draw.material, scene.lights,
                          sh, scene.eye, scene.viewer_direction)
        attrs[:, COLOR] = shade.apply_hdr(lit, sh.hdr, hdr_max)
    return attrs


def _hdr_max(scene: Scene) -> float:
    """The largest value the scene's lighting can reach, over all its draws (the divisor
    of HDR ``max-normalize``, the course's "aperture" correction)."""
    return max(shade.hdr_max(d.material, scene.lights, scene.shading, d.colors)
               for d in scene.draws)


def _lit_per_fragment(scene: Scene, draw: Draw) -> bool:
    sh = scene.shading
    return sh.model != "unlit" and (sh.frequency == "per-fragment"
                                    or draw.primitive != "triangles")


def _fragment_stage(scene: Scene, draw: Draw, values: Array, hdr_max: float) -> Array:
    """Fragment colour (linear RGBA, HDR-corrected) from the interpolated varyings: colour,
    and for per-fragment lighting world position and normal (:data:`VARYINGS`)."""
    sh = scene.shading
    rgba = values[:, 0:4]
    if _lit_per_fragment(scene, draw):
        rgba = shade.shade(sh.model, values[:, 4:7], values[:, 7:10], rgba, draw.material,
                           scene.lights, sh, scene.eye, scene.viewer_direction)
        return shade.apply_hdr(rgba, sh.hdr, hdr_max)
    if sh.model == "unlit":
        return shade.apply_hdr(rgba, sh.hdr, hdr_max)
    return rgba  # per-vertex lighting: already corrected at the vertices


#: The varyings a fragment needs: its colour, and for per-fragment lighting also the world
#: position and normal (in this order).
VARYINGS = np.r_[np.arange(4, 8), np.arange(8, 14)]


def _interpolate(mode: str, weights: Array, inv_w: Array, values: Array,
                 flat_color: Array) -> Array:
    """Varyings at the fragments from F×k weights, F×k 1/w and F×k×A vertex values; with
    ``flat`` the colour is the provoking vertex's, position and normal stay smooth."""
    if mode == "noperspective":
        return raster.interpolate_noperspective(weights, values)
    out = raster.interpolate_smooth(weights, inv_w, values)
    if mode == "flat":
        out[:, 0:4] = flat_color
    return out


@dataclass
class _Chunk:
    """Rasterized fragments of one draw, a memory-bounded piece at a time."""

    prim: Array  # F, index into the clipped primitives
    x: Array
    y: Array
    weights: Array  # F×k screen-space weights of the primitive's vertices
    dw_dx: Array  # F×k their change per pixel along x
    dw_dy: Array
    uncertain: Array  # F bool: coverage could differ on the target
    may_x: Array  # pixels the target may cover although the reference does not
    may_y: Array


def _window(verts: Array, state_viewport: tuple[int, int, int, int] | None,
            depth_range: tuple[float, float], width: int, height: int) -> Array:
    k = verts.shape[1]
    flat = verts.reshape(-1, verts.shape[2])
    ndc = transform.perspective_divide(flat[:, CLIP])
    vp = state_viewport or (0, 0, width, height)
    return transform.viewport_transform(ndc, vp, depth_range).reshape(-1, k, 3)


def depth_gradients(clip_verts: Array, viewport: tuple[int, int, int, int],
                    depth_range: tuple[float, float]) -> tuple[Array, Array]:
    """The window-space depth plane of each triangle (K×3×4 clip-space vertices, before
    clipping): ``∂z_w/∂x_w`` and ``∂z_w/∂y_w`` (K×2), and where they exist (K bool).

    Window depth is affine in window x and y over a triangle (OpenGL 4.6 §14.6.1), so the
    plane ``z_ndc = α·x_ndc + β·y_ndc + γ`` holds at every point of it, clipped or not:
    ``z_c = α·x_c + β·y_c + γ·w_c`` at its three clip-space vertices, a 3×3 system solved
    here (Cramer, rows scaled to unit size). It is taken from the vertices as given, never
    from the snapped or the clipper's vertices, so clipping and snapping do not move it.
    A triangle that projects to a line has no plane (False)."""
    m = clip_verts[..., [0, 1, 3]]
    rhs = clip_verts[..., 2]
    scale = np.abs(m).max(axis=2)
    scale = np.where(scale > 0, scale, 1.0)
    m, rhs = m / scale[..., None], rhs / scale
    r0, r1, r2 = m[:, 0], m[:, 1], m[:, 2]
    c12, c20, c01 = np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)
    det = np.einsum("ij,ij->i", r0, c12)
    ok = np.abs(det) > 1e-12
    safe = np.where(ok, det, 1.0)[:, None]
    coef = (rhs[:, 0, None] * c12 + rhs[:, 1, None] * c20 + rhs[:, 2, None] * c01) / safe
    ok &= np.all(np.isfinite(coef), axis=1)
    _, _, vw, vh = viewport
    s = (depth_range[1] - depth_range[0]) / 2.0
    grad = np.stack([coef[:, 0] * s * 2.0 / vw, coef[:, 1] * s * 2.0 / vh], axis=1)
    return np.where(ok[:, None], grad, 0.0), ok


@dataclass
class _Primitives:
    """A draw after clipping and culling: P×k×A vertex values, P×k×3 window positions,
    the provoking vertex's values, and the rasterized fragment chunks; for triangles also
    the depth plane's window-space gradient (P×2) and where it exists (P)."""

    verts: Array
    win: Array
    flat: Array
    chunks: Iterator[_Chunk]
    depth_grad: Array | None = None
    depth_ok: Array | None = None
    varyings: Array = field(init=False)  # k×P×A: what the fragment stage interpolates
    inv_w: Array = field(init=False)  # P×k: 1/w_clip of each vertex

    def __post_init__(self) -> None:
        cols = VARYINGS[: self.verts.shape[2] - 4]
        self.varyings = np.ascontiguousarray(self.verts[:, :, cols].transpose(1, 0, 2))
        self.inv_w = 1.0 / self.verts[:, :, 3]


def _geometry(scene: Scene, draw: Draw, settings: Settings, target: Precision,
              hdr_max: float) -> _Primitives:
    """Stages 1–3 for one draw: vertex transform, culling and clipping, viewport, snapping,
    back-face culling and rasterization (lazily, chunk by chunk)."""
    W, H = scene.width, scene.height
    st = draw.state
    attrs = _vertex_stage(scene, draw, hdr_max)
    if not _lit_per_fragment(scene, draw):
        attrs = attrs[:, :8]  # world position and normal are not needed past the vertices
    prims = attrs[draw.indices]  # K×k×A
    del attrs
    visible = clip.frustum_cull(prims[..., CLIP])
    if not visible.all():
        prims = prims[visible]
    clipper = {"triangles": clip.clip_triangles, "lines": clip.clip_lines,
               "points": clip.clip_points}[draw.primitive]
    screen_linear = scene.shading.interpolation == "noperspective"
    if screen_linear:
        # A clipped vertex must get the value a screen-linear interpolation of the original
        # primitive has there: interpolate f·w in clip space and divide by w afterwards
        # (at clip parameter t the screen parameter is t·w_b / ((1 − t)·w_a + t·w_b)).
        prims = prims.copy()
        prims[..., 4:] *= prims[..., 3:4]
    clipped = clipper(prims)
    verts = clipped.vertices
    flat = prims[clipped.source, -1]  # the provoking vertex: the last of the primitive
    if draw.primitive == "triangles":
        grad, grad_ok = depth_gradients(prims[..., CLIP], st.viewport or (0, 0, W, H),
                                        st.depth_range)
        grad, grad_ok = grad[clipped.source], grad_ok[clipped.source]
    del prims
    if screen_linear:
        verts[..., 4:] /= verts[..., 3:4]
        flat[..., 4:] /= flat[..., 3:4]
    win = (_window(verts, st.viewport, st.depth_range, W, H) if len(verts)
           else np.zeros((0, verts.shape[1], 3)))
    bits = settings.subpixel_bits
    if draw.primitive == "triangles":
        fixed = raster.snap(win[..., :2], bits)
        area2 = raster.setup_triangles(fixed, bits).area2
        keep_mask = clip.backface_keep(area2, st.cull, st.front_face) & (area2 != 0)
        keep = np.flatnonzero(keep_mask)
        if not keep_mask.all():
            fixed, verts, win, flat = fixed[keep], verts[keep], win[keep], flat[keep]
            grad, grad_ok = grad[keep], grad_ok[keep]
        setup = raster.setup_triangles(fixed, bits)
        unc = raster.vertex_uncertainty(win[..., :2], clipped.generated[keep], bits, target)
        # inner mesh edges matter only where the target could disagree on the edge
        ambiguous = (unc[:, [1, 2, 0]] + unc[:, [2, 0, 1]]) > 0
        if target.tie_rule != settings.tie_rule:
            ambiguous[:] = True
        shared = raster.shared_edges(fixed, setup.orient, ambiguous)

        def triangle_chunks() -> Iterator[_Chunk]:
            for f in raster.triangle_fragment_chunks(setup, unc, shared, W, H, bits,
                                                     settings.tie_rule, target):
                yield _Chunk(f.prim, f.x, f.y, f.bary, setup.dbary_dx[f.prim],
                             setup.dbary_dy[f.prim], f.uncertain, f.may_x, f.may_y)

        return _Primitives(verts, win, flat, triangle_chunks(), grad, grad_ok)
    if draw.primitive == "lines":
        fixed = raster.snap(win[..., :2], bits)
        snapped = fixed / raster.fixed_scale(bits)
        unc = raster.vertex_uncertainty(win[..., :2], clipped.generated, bits, target)
        lf = raster.rasterize_lines(fixed, unc, W, H, st.line_width, bits)
        d = snapped[lf.prim, 1] - snapped[lf.prim, 0]
        dt = d / np.maximum((d * d).sum(axis=1, keepdims=True), 1e-300)  # ∂t/∂(x, y)
        chunk = _Chunk(lf.prim, lf.x, lf.y, raster.line_weights(lf.t),
                       np.stack([-dt[:, 0], dt[:, 0]], axis=1),
                       np.stack([-dt[:, 1], dt[:, 1]], axis=1),
                       lf.uncertain, lf.may_x, lf.may_y)
        return _Primitives(verts, win, flat, iter([chunk]))
    pf = raster.rasterize_points(win[:, 0, :2], st.point_size, W, H, bits,
                                 settings.tie_rule, target)
    ones, zeros = np.ones((len(pf.prim), 1)), np.zeros((len(pf.prim), 1))
    chunk = _Chunk(pf.prim, pf.x, pf.y, ones, zeros, zeros, pf.uncertain, pf.may_x, pf.may_y)
    return _Primitives(verts, win, flat, iter([chunk]))


def _shade_chunk(scene: Scene, draw: Draw, prims: _Primitives, chunk: _Chunk,
                 samples: Array, model: precision.PrecisionModel, hdr_max: float
                 ) -> tuple[Array, Array]:
    """Stage 4 for a chunk, at every sample offset: V×F×4 colours and V×F depths.

    Depth is affine in window space and clamped to the depth range (:class:`_Depth`);
    colours and the lighting varyings are interpolated as the case's interpolation mode
    says."""
    prim = chunk.prim
    # F×k×A, laid out vertex-major so that each values[:, k] is contiguous
    values = np.ascontiguousarray(prims.varyings[:, prim]).transpose(1, 0, 2)
    inv_w = prims.inv_w[prim]
    flat_color = prims.flat[prim][:, COLOR]
    lo, hi = sorted(draw.state.depth_range)
    depth = _Depth(prims, chunk)
    rgba = np.empty((len(samples), len(prim), 4))
    z = np.empty((len(samples), len(prim)))
    for i, (ox, oy, bias) in enumerate(samples[:, :3]):
        w = chunk.weights + chunk.dw_dx * ox + chunk.dw_dy * oy
        varyings = _interpolate(scene.shading.interpolation, w, inv_w, values, flat_color)
        rgba[i] = _fragment_stage(scene, draw, varyings, hdr_max)
        if bias:
            rgba[i] += bias * precision.arithmetic_error(rgba[i], model)
        z[i] = np.clip(depth.at(w, ox, oy), lo, hi)
    return rgba, z


class _Depth:
    """Window depth of a chunk's fragments at the pixel centre moved by (ox, oy).

    Triangles: the exact depth plane (:func:`depth_gradients`) through the first vertex's
    window position and depth, evaluated at the unsnapped sample position — GL interpolates
    z linearly in window space over the primitive (OpenGL 4.6 §14.6.1), and a vertex the
    clipper made keeps the depth of its exact clip-space intersection. Lines and points,
    and triangles without a plane: the screen-space weights ``w`` of their vertices' depths.
    What does not depend on the sample is worked out once per chunk."""

    def __init__(self, prims: _Primitives, chunk: _Chunk) -> None:
        prim = chunk.prim
        self.fz = prims.win[prim, :, 2][..., None]
        self.ok: Array | None = None
        if prims.depth_grad is not None and prims.depth_ok is not None:
            ref = prims.win[prim, 0]
            g = prims.depth_grad[prim]
            self.gx, self.gy, self.ok = g[:, 0], g[:, 1], prims.depth_ok[prim]
            self.centre = (ref[:, 2] + self.gx * (chunk.x + 0.5 - ref[:, 0])
                           + self.gy * (chunk.y + 0.5 - ref[:, 1]))

    def at(self, w: Array, ox: float, oy: float) -> Array:
        if self.ok is None:
            return raster.weighted_sum(w, self.fz)[:, 0]
        plane = self.centre + self.gx * ox + self.gy * oy
        if self.ok.all():
            return plane
        return np.where(self.ok, plane, raster.weighted_sum(w, self.fz)[:, 0])


def render(case: Case, settings: Settings | None = None, target: Precision | None = None,
           tolerances: bool = True) -> ReferenceFrame:
    """Render ``case`` with the reference pipeline.

    ``settings`` is how the reference rasterizes (8 subpixel bits, GL's tie rule);
    ``target`` what the renderer under test declares, which decides the coverage classes
    (by default the same as the reference). With ``tolerances=False`` only the centre
    sample is evaluated (the image alone, faster; intervals then hold the arithmetic
    widening only).
    """
    settings = settings or Settings()
    target = target or Precision(settings.subpixel_bits, settings.tie_rule)
    t0 = time.perf_counter()
    scene = resolve(case)
    model = precision.precision_model(case.tolerance)
    depth_tested = any(draw.state.depth.test for draw in scene.draws)
    samples = (precision.samples(model, case.output.format == "unorm8", depth_tested)
               if tolerances else np.zeros((1, 4)))
    out = case.output
    W, H = out.width, out.height
    fb = Framebuffer.cleared(out, len(samples))
    depth_slack = samples[:, 3] * model.depth_abs
    written = np.zeros(W * H, dtype=bool)
    unsure = np.zeros(W * H, dtype=bool)
    hdr_max = _hdr_max(scene)
    for draw in scene.draws:
        prims = _geometry(scene, draw, settings, target, hdr_max)
        ds = DrawState(draw.state.depth, draw.state.stencil, draw.state.blend,
                       draw.state.color_mask)
        for chunk in prims.chunks:
            rgba, z = _shade_chunk(scene, draw, prims, chunk, samples, model, hdr_max)
            pixel = chunk.y * W + chunk.x
            passed = write_fragments(fb, pixel, rgba, z, ds, depth_slack)
            if any(draw.state.color_mask):
                written[pixel[passed[0]]] = True
            unsure[pixel[chunk.uncertain]] = True
            unsure[chunk.may_y * W + chunk.may_x] = True
    coverage = np.where(unsure, MAY, np.where(written, MUST, MUST_NOT)).astype(np.uint8)

    def top_down(a: Array, *trail: int) -> Array:
        return a.reshape(H, W, *trail)[::-1].copy()

    lo, hi = precision.color_interval(fb.color, model, out.format == "unorm8")
    dlo, dhi = precision.depth_interval(fb.depth, model)
    value_mask = coverage != MAY
    frame = ReferenceFrame(
        color=top_down(fb.color[0], 4).astype(np.float32),
        encoding=out.encoding,
        depth=top_down(fb.depth[0]).astype(np.float32),
        stencil=top_down(fb.stencil[0]).astype(np.uint8),
        meta={
            "renderer": "renderconf reference",
            "subpixel_bits": settings.subpixel_bits,
            "tie_rule": settings.tie_rule,
            "target_precision": {"subpixel_bits": target.subpixel_bits,
                                 "tie_rule": target.tie_rule},
            "format": out.format,
            "seconds": time.perf_counter() - t0,
        },
        coverage=top_down(coverage),
        lo=top_down(lo, 4).astype(np.float32),
        hi=top_down(hi, 4).astype(np.float32),
        value_mask=top_down(value_mask),
        depth_lo=top_down(dlo).astype(np.float32),
        depth_hi=top_down(dhi).astype(np.float32),
    )
    return frame

