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
from dataclasses import dataclass

import numpy as np

from renderconf.case import Case
from renderconf.frame import MAY, MUST, MUST_NOT, ReferenceFrame
from renderconf.reference_impl import clip, precision, raster, shade, transform
from renderconf.reference_impl.raster import Precision
from renderconf.reference_impl.visibility import DrawState, Framebuffer, write_fragments
from renderconf.scene import Draw, Scene, resolve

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


def _vertex_stage(scene: Scene, draw: Draw) -> Array:
    """Per-vertex attributes: clip position, colour, world position and normal. With
    per-vertex (Gouraud) lighting the colour is already the lit, HDR-corrected colour."""
    world_h = draw.positions @ draw.model.T
    w = np.where(world_h[:, 3:4] != 0, world_h[:, 3:4], 1.0)
    world = world_h[:, :3] / w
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
        attrs[:, COLOR] = shade.apply_hdr(lit, sh.hdr, _hdr_max(scene, draw))
    return attrs


def _hdr_max(scene: Scene, draw: Draw) -> float:
    return shade.hdr_max(draw.material, scene.lights, scene.shading)


def _fragment_stage(scene: Scene, draw: Draw, values: Array) -> Array:
    """Fragment colour (linear RGBA, HDR-corrected) from interpolated attributes F×A."""
    sh = scene.shading
    rgba = values[:, COLOR]
    if sh.model != "unlit" and (sh.frequency == "per-fragment" or draw.primitive != "triangles"):
        rgba = shade.shade(sh.model, values[:, WORLD], values[:, NORMAL], rgba, draw.material,
                           scene.lights, sh, scene.eye, scene.viewer_direction)
        return shade.apply_hdr(rgba, sh.hdr, _hdr_max(scene, draw))
    if sh.model == "unlit":
        return shade.apply_hdr(rgba, sh.hdr, 1.0)
    return rgba  # per-vertex lighting: already corrected at the vertices


def _interpolate(mode: str, weights: Array, verts: Array, flat_values: Array) -> Array:
    """Attributes at the fragments from the F×k weights and F×k×A vertex values."""
    inv_w = 1.0 / verts[:, :, 3]
    if mode == "flat":
        out = raster.interpolate_smooth(weights, inv_w, verts)
        out[:, COLOR] = flat_values[:, COLOR]
        return out
    if mode == "noperspective":
        out = raster.interpolate_noperspective(weights, verts)
        out[:, CLIP] = raster.interpolate_smooth(weights, inv_w, verts[:, :, CLIP])
        return out
    return raster.interpolate_smooth(weights, inv_w, verts)


@dataclass
class _DrawFragments:
    pixel: Array  # F, flattened y-up index
    uncertain: Array  # F bool
    may_pixels: Array  # pixels the target may cover although the reference does not
    rgba: Array  # V×F×4
    z: Array  # V×F


def _window(verts: Array, state_viewport: tuple[int, int, int, int] | None,
            depth_range: tuple[float, float], width: int, height: int) -> Array:
    k = verts.shape[1]
    flat = verts.reshape(-1, verts.shape[2])
    ndc = transform.perspective_divide(flat[:, CLIP])
    vp = state_viewport or (0, 0, width, height)
    return transform.viewport_transform(ndc, vp, depth_range).reshape(-1, k, 3)


def _draw(scene: Scene, draw: Draw, settings: Settings, target: Precision,
          offsets: Array) -> _DrawFragments:
    """Everything from vertices to shaded fragments, for one draw."""
    W, H = scene.width, scene.height
    st = draw.state
    attrs = _vertex_stage(scene, draw)
    prims = attrs[draw.indices]  # K×k×A
    prims = prims[clip.frustum_cull(prims[..., CLIP])]
    clipper = {"triangles": clip.clip_triangles, "lines": clip.clip_lines,
               "points": clip.clip_points}[draw.primitive]
    clipped = clipper(prims)
    verts = clipped.vertices
    flat_values = prims[clipped.source, -1]  # the provoking vertex: last of the primitive
    win = _window(verts, st.viewport, st.depth_range, W, H) if len(verts) else \
        np.zeros((0, verts.shape[1], 3))
    bits = settings.subpixel_bits
    v = len(offsets)
    if draw.primitive == "triangles":
        fixed = raster.snap(win[..., :2], bits)
        setup = raster.setup_triangles(fixed, bits)
        keep = clip.backface_keep(setup.area2, st.cull, st.front_face) & (setup.area2 != 0)
        keep_idx = np.flatnonzero(keep)
        fixed, verts, win = fixed[keep_idx], verts[keep_idx], win[keep_idx]
        flat_values = flat_values[keep_idx]
        generated = clipped.generated[keep_idx]
        setup = raster.setup_triangles(fixed, bits)
        unc = raster.vertex_uncertainty(win[..., :2], generated, bits, target)
        shared = raster.shared_edges(fixed, setup.orient)
        frags = raster.rasterize_triangles(setup, unc, shared, W, H, bits, settings.tie_rule,
                                           target)
        prim = frags.prim
        base_w = frags.bary
        dwx, dwy = setup.dbary_dx[prim], setup.dbary_dy[prim]
        x, y, uncertain = frags.x, frags.y, frags.uncertain
        may_x, may_y = frags.may_x, frags.may_y
    else:
        xy = win[..., :2]
        if draw.primitive == "lines":
            unc_px = 0.0 if target.subpixel_bits == bits else 2.0 ** -bits
            snapped = raster.snap(xy, bits) / raster.fixed_scale(bits)
            lf = raster.rasterize_lines(snapped, W, H, st.line_width, unc_px)
            prim, x, y, uncertain = lf.prim, lf.x, lf.y, lf.uncertain
            may_x, may_y = lf.may_x, lf.may_y
            base_w = raster.line_weights(lf.t)
            d = snapped[prim, 1] - snapped[prim, 0]
            dt = d / np.maximum((d * d).sum(axis=1, keepdims=True), 1e-300)
            dwx = np.stack([-dt[:, 0], dt[:, 0]], axis=1)
            dwy = np.stack([-dt[:, 1], dt[:, 1]], axis=1)
        else:
            unc_px = 0.0 if target.subpixel_bits == bits else 2.0 ** -bits
            pf = raster.rasterize_points(xy[:, 0], st.point_size, W, H, unc_px)
            prim, x, y, uncertain = pf.prim, pf.x, pf.y, pf.uncertain
            may_x = may_y = np.zeros(0, dtype=np.int64)
            base_w = np.ones((len(prim), 1))
            dwx = dwy = np.zeros((len(prim), 1))
    fv = verts[prim]
    fz = win[prim, :, 2]
    rgba = np.empty((v, len(prim), 4))
    z = np.empty((v, len(prim)))
    for i, (ox, oy) in enumerate(offsets):
        w = base_w + dwx * ox + dwy * oy
        values = _interpolate(scene.shading.interpolation, w, fv, flat_values[prim])
        rgba[i] = _fragment_stage(scene, draw, values)
        z[i] = np.clip(np.einsum("fk,fk->f", w, fz), *sorted(st.depth_range))
    return _DrawFragments(y * W + x, uncertain, may_y * W + may_x, rgba, z)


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
    offsets = precision.sample_offsets(model.position_px) if tolerances else np.zeros((1, 2))
    out = case.output
    W, H = out.width, out.height
    fb = Framebuffer.cleared(out, len(offsets))
    written = np.zeros(W * H, dtype=bool)
    unsure = np.zeros(W * H, dtype=bool)
    for draw in scene.draws:
        frags = _draw(scene, draw, settings, target, offsets)
        ds = DrawState(draw.state.depth, draw.state.stencil, draw.state.blend,
                       draw.state.color_mask)
        passed = write_fragments(fb, frags.pixel, frags.rgba, frags.z, ds)
        if any(draw.state.color_mask):
            written[frags.pixel[passed[0]]] = True
        unsure[frags.pixel[frags.uncertain]] = True
        unsure[frags.may_pixels] = True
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

