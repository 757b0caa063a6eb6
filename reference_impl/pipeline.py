"""The whole reference pipeline: a case in, the rendered frame out.

For every draw (mesh), in order:

1. vertex transform (:mod:`.transform`) — world position ``M·x``, world normal
   ``(M⁻¹)ᵀ·n`` (renormalized under GL_NORMALIZE), clip position ``P·V·M·x``, vertex
   colours in linear sRGB (:mod:`.color`); per-vertex lighting happens here (under
   two-sided lighting both the front and the back colour);
2. culling and clipping (:mod:`.clip`), then perspective division and the viewport;
3. rasterization (:mod:`.raster`) on the snapped window coordinates, back-face culling on
   their exact signed area, whose sign also says which colour (or, per fragment, which
   normal and material) a polygon takes under two-sided lighting;
4. attribute interpolation and fragment shading (:mod:`.shade`);
5. visibility tests and blending (:mod:`.visibility`) into buffers that store what the
   output says (:mod:`.color`).

Where a draw's triangles must overlap and nothing blends, stages 4 and 5 run the other way
round (deferred shading, :func:`_deferred`): no visibility test reads a colour, so the
tests run on depths (and stencil) first, and only the fragment each pixel keeps — the last
one to pass — is shaded. The frame is the same, bit for bit; the hidden and overdrawn
fragments are never shaded.

The frame comes back with row 0 at the *top* (window space has row 0 at the bottom).

:func:`render` can run the framebuffer pass at several :class:`Variant` s at once — the
sample moved off the pixel centre, the fragment colour perturbed, the depth test's depth
moved — and hands back every variant's buffers and the rasterized primitives of every
draw; a verifier builds tolerance intervals and coverage classes from them
(:mod:`renderconf.expectation`). The pipeline itself knows nothing of tolerances.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import GL, Precision
from renderconf.model.scene import COLOR_MATERIAL_TRACKS, Draw, Scene, resolve
from renderconf.reference_impl import clip, color, raster, shade, transform
from renderconf.reference_impl.visibility import (
    DrawState,
    Framebuffer,
    last_fragments,
    write_fragments,
)

Array = np.ndarray

# Columns of the per-vertex attribute array that the clipper and interpolators carry.
CLIP = slice(0, 4)
COLOR = slice(4, 8)
WORLD = slice(8, 11)
NORMAL = slice(11, 14)
N_ATTR = 14
#: Per-vertex (Gouraud) lighting keeps only CLIP and COLOR past the vertices; under
#: two-sided lighting the back colour follows (GL 2.1 §2.14.1: both are computed at the
#: vertices, the polygon's facing picks one).
GOURAUD_ATTR = 8
BACK_COLOR = slice(8, 12)


@dataclass(frozen=True)
class Variant:
    """One evaluation of the fragment stage and the visibility tests: the sample moved by
    ``(dx, dy)`` pixel from the pixel centre, the shaded RGBA passed through ``color``
    (None: unchanged) before it is stored, and the depth test seeing the incoming
    fragment's depth moved by ``depth_slack``
    (:func:`renderconf.reference_impl.visibility.depth_test`)."""

    dx: float = 0.0
    dy: float = 0.0
    color: Callable[[Array], Array] | None = None
    depth_slack: float = 0.0


#: The pixel centre alone: the image.
CENTRE: tuple[Variant, ...] = (Variant(),)


@dataclass(frozen=True)
class Primitives:
    """What one draw rasterized, after clipping and back-face culling: ``kind``
    (triangles, lines or points), the unsnapped window positions ``window`` (P×k×2), the
    snapped ones ``fixed`` (P×k×2 fixed units, :func:`raster.snap`), which vertices the
    clipper made (``generated``, P×k), the line width and point size, and the viewport."""

    kind: str
    window: Array
    fixed: Array
    generated: Array
    line_width: float
    point_size: float
    viewport: tuple[int, int, int, int]


@dataclass
class Rendering:
    """What :func:`render` hands back: the ``frame`` (the first variant's image, depth and
    stencil, row 0 at the top); every variant's stored colours ``color`` (V×H×W×4) and
    depths ``depth`` (V×H×W), row 0 at the top; ``written`` (H×W): the pixels a fragment
    of the first variant was written to with some colour channel enabled; and the
    rasterized primitives of every draw, in draw order."""

    frame: Frame
    color: Array
    depth: Array
    written: Array
    primitives: list[Primitives]


def _vertex_stage(scene: Scene, draw: Draw, hdr_max: float) -> Array:
    """Per-vertex attributes: clip position, colour (converted to linear sRGB,
    :func:`color.vertex_colors_linear`), world position and normal (``(M⁻¹)ᵀ·n``,
    renormalized under GL_NORMALIZE, :func:`transform.transform_normals`). With per-vertex
    (Gouraud) lighting only the clip position and the lit, HDR-corrected colour remain
    (:data:`GOURAUD_ATTR`), and under two-sided lighting the back colour (:data:`BACK_COLOR`);
    unlit, only the clip position and the colour are needed and made."""
    sh = scene.shading
    if sh.model == "unlit":
        mvp = transform.model_view_projection(scene.projection, scene.view, draw.model)
        attrs = np.empty((len(draw.positions), GOURAUD_ATTR))
        attrs[:, CLIP] = transform.to_clip(draw.positions, mvp)
        attrs[:, COLOR] = color.vertex_colors_linear(draw.colors, draw.color_space)
        return attrs
    world_h = draw.positions @ draw.model.T
    w = np.where(world_h[:, 3:4] != 0, world_h[:, 3:4], 1.0)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        world = world_h[:, :3] / w  # points at infinity stay infinite
    normals = (transform.transform_normals(draw.normals, draw.model, sh.normalize)
               if draw.normals is not None else np.zeros((len(world), 3)))
    colors = color.vertex_colors_linear(draw.colors, draw.color_space)
    mvp = transform.model_view_projection(scene.projection, scene.view, draw.model)
    attrs = np.empty((len(world), N_ATTR))
    attrs[:, CLIP] = transform.to_clip(draw.positions, mvp)
    attrs[:, COLOR] = colors
    attrs[:, WORLD] = world
    attrs[:, NORMAL] = normals
    if _lit_per_fragment(scene, draw):
        return attrs
    out = attrs[:, :GOURAUD_ATTR]
    out[:, COLOR] = shade.apply_hdr(
        shade.shade(sh.model, world, normals, colors, draw.material, scene.lights, sh,
                    scene.eye, scene.viewer_direction), sh.hdr, hdr_max)
    if not sh.two_sided:
        return out
    back = shade.shade_back(sh.model, world, normals, colors, draw.back, scene.lights, sh,
                            scene.eye, scene.viewer_direction)
    return np.concatenate([out, shade.apply_hdr(back, sh.hdr, hdr_max)], axis=1)


def _hdr_max(scene: Scene) -> float:
    """The largest value the scene's lighting can reach, over all its draws (the divisor
    of HDR ``max-normalize``, the course's "aperture" correction)."""
    return scene.hdr_max


def _lit_per_fragment(scene: Scene, draw: Draw) -> bool:
    sh = scene.shading
    return sh.model != "unlit" and (sh.frequency == "per-fragment"
                                    or draw.primitive != "triangles")


def _fragment_stage(scene: Scene, draw: Draw, values: Array, hdr_max: float,
                    back_facing: Array | None = None) -> Array:
    """Fragment colour (linear RGBA, HDR-corrected) from the interpolated varyings: colour,
    and for per-fragment lighting world position and normal (:data:`VARYINGS`). Under
    two-sided lighting a fragment of a back-facing triangle (``back_facing``, F bool; None
    for lines and points, which face front) is lit with ``−n`` and the back material
    (:func:`shade.shade_faces`)."""
    sh = scene.shading
    rgba = values[:, 0:4]
    if _lit_per_fragment(scene, draw):
        rest = (scene.lights, sh, scene.eye, scene.viewer_direction)
        if sh.two_sided and back_facing is not None:
            rgba = shade.shade_faces(sh.model, values[:, 4:7], values[:, 7:10], rgba,
                                     (draw.material, draw.back), back_facing, *rest)
        else:
            rgba = shade.shade(sh.model, values[:, 4:7], values[:, 7:10], rgba,
                               draw.material, *rest)
        return shade.apply_hdr(rgba, sh.hdr, hdr_max)
    if sh.model == "unlit":
        return shade.apply_hdr(rgba, sh.hdr, hdr_max)
    return rgba  # per-vertex lighting: already corrected at the vertices


#: The varyings a fragment needs: its colour, and for per-fragment lighting also the world
#: position and normal (in this order).
VARYINGS = np.r_[np.arange(4, 8), np.arange(8, 14)]
assert np.array_equal(VARYINGS, np.arange(4, N_ATTR))  # the columns from 4 on, in order


def _interpolate(mode: str, weights: Array, inv_w: Array, values: Array,
                 flat_color: Array | None) -> Array:
    """Varyings at the fragments from F×k weights (or S×F×k: S sample positions), F×k
    1/w and F×k×A vertex values; with ``flat`` the colour is the provoking vertex's
    (``flat_color``, F×4), position and normal stay smooth."""
    if mode == "noperspective":
        return raster.interpolate_noperspective(weights, values)
    out = raster.interpolate_smooth(weights, inv_w, values)
    if mode == "flat":
        assert flat_color is not None
        out[..., 0:4] = flat_color
    return out


@dataclass
class _Chunk:
    """Rasterized fragments of one draw, a memory-bounded piece at a time."""

    prim: Array  # F, index into the clipped primitives
    x: Array
    y: Array
    weights: Array  # F×k screen-space weights of the primitive's vertices
    dw: tuple[Array, Array]  # P×k each: their change per pixel along x and y, per primitive

    @cached_property
    def dw_dx(self) -> Array:
        """F×k: the change of each fragment's weights per pixel along x (its primitive's)."""
        return self.dw[0][self.prim]

    @cached_property
    def dw_dy(self) -> Array:
        """F×k: the same along y."""
        return self.dw[1][self.prim]


def _window(verts: Array, viewport: tuple[int, int, int, int],
            depth_range: tuple[float, float]) -> Array:
    k = verts.shape[1]
    if len(verts) == 0:
        return np.zeros((0, k, 3))
    flat = verts.reshape(-1, verts.shape[2])
    ndc = transform.perspective_divide(flat[:, CLIP])
    return transform.viewport_transform(ndc, viewport, depth_range).reshape(-1, k, 3)


def _cross(a: Array, b: Array) -> Array:
    """Row-wise ``a × b`` of K×3 arrays, ``(a₁b₂ − a₂b₁, a₂b₀ − a₀b₂, a₀b₁ − a₁b₀)``: the
    products and differences of ``np.cross``, without its axis handling (which costs more
    than the arithmetic on a few triangles)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    out = np.empty(a.shape)
    np.subtract(a1 * b2, a2 * b1, out=out[:, 0])
    np.subtract(a2 * b0, a0 * b2, out=out[:, 1])
    np.subtract(a0 * b1, a1 * b0, out=out[:, 2])
    return out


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
    a = np.abs(m)
    scale = np.maximum(np.maximum(a[..., 0], a[..., 1]), a[..., 2])  # max |m| per row
    scale = np.where(scale > 0, scale, 1.0)
    m, rhs = m / scale[..., None], rhs / scale
    r0, r1, r2 = m[:, 0], m[:, 1], m[:, 2]
    c12, c20, c01 = _cross(r1, r2), _cross(r2, r0), _cross(r0, r1)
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
    the provoking vertex's values, the rasterized fragment chunks, the change of the
    vertices' weights per pixel (``dw``: along x and along y, P×k each) and the overdraw
    they must have (:func:`overdraw`; 0 for lines and points); for triangles also the
    depth plane's window-space gradient (P×2) and where it exists (P), and which
    triangles are back-facing (P)."""

    verts: Array
    win: Array
    flat: Array
    chunks: Iterator[_Chunk]
    dw: tuple[Array, Array]
    overdraw: float
    depth_grad: Array | None = None
    depth_ok: Array | None = None
    back_facing: Array | None = None
    inv_w: Array = field(init=False)  # P×k: 1/w_clip of each vertex
    by_vertex: Array = field(init=False)  # k×P×A: the vertex values, vertex-major

    def __post_init__(self) -> None:
        self.inv_w = 1.0 / self.verts[:, :, 3]
        self.by_vertex = np.ascontiguousarray(self.verts.transpose(1, 0, 2))

    @cached_property
    def depth_planes(self) -> tuple[Array, ...]:
        """Per triangle, its depth plane (:class:`_Depth`) as five contiguous arrays (P
        each): the first vertex's window x, y and depth, and the plane's gradient along x
        and y."""
        assert self.depth_grad is not None
        columns = (self.win[:, 0, 0], self.win[:, 0, 1], self.win[:, 0, 2],
                   self.depth_grad[:, 0], self.depth_grad[:, 1])
        return tuple(np.ascontiguousarray(c) for c in columns)

    def varyings(self, prim: Array, skip: int = 0) -> Array:
        """F×k×A: what the fragment stage interpolates (:data:`VARYINGS`, the columns from
        4 on, but the first ``skip`` of them) at the vertices of the primitives ``prim``
        (F), laid out vertex-major so that each ``[:, k]`` is contiguous; gathered for
        these primitives alone, from the vertex-major copy made once per draw."""
        return np.take(self.by_vertex[:, :, 4 + skip:], prim, axis=1).transpose(1, 0, 2)


@dataclass
class _Clipped:
    """A draw's primitives after culling and clipping: vertex values (P×k×A), window
    positions (P×k×3), the provoking vertex's values, which vertices the clipper made,
    and for triangles the depth plane (:func:`depth_gradients`)."""

    verts: Array
    win: Array
    flat: Array
    generated: Array
    grad: Array | None
    grad_ok: Array | None
    back_facing: Array | None = None  # P bool, for triangles; lines and points face front

    def keep(self, sel: Array) -> None:
        """Keep only the primitives ``sel``."""
        self.verts, self.win, self.flat = self.verts[sel], self.win[sel], self.flat[sel]
        self.generated = self.generated[sel]
        if self.grad is not None and self.grad_ok is not None:
            self.grad, self.grad_ok = self.grad[sel], self.grad_ok[sel]

    def face(self, back_facing: Array) -> None:
        """Record each polygon's facing; where the vertices carry a front and a back colour
        (per-vertex two-sided lighting, GL 2.1 §2.14.1), a back-facing polygon takes its
        vertices' back colours — the provoking vertex's too — and the back colours go."""
        self.back_facing = back_facing
        if self.verts.shape[2] != BACK_COLOR.stop:  # no back colours at the vertices
            return
        b = back_facing
        self.verts[b, :, COLOR] = self.verts[b, :, BACK_COLOR]
        self.flat[b, COLOR] = self.flat[b, BACK_COLOR]
        self.verts = self.verts[..., :GOURAUD_ATTR]
        self.flat = self.flat[..., :GOURAUD_ATTR]


def _clip_stage(scene: Scene, draw: Draw, viewport: tuple[int, int, int, int],
                hdr_max: float) -> _Clipped:
    """Stages 1–2 for one draw: vertex transform, frustum culling, clipping, perspective
    division and the viewport. Culling and clipping decide on the vertices' outcodes
    (:func:`clip.outcodes`), worked out once per vertex."""
    st = draw.state
    attrs = _vertex_stage(scene, draw, hdr_max)
    codes = clip.outcodes(attrs[:, CLIP])[draw.indices]  # once per vertex; K×k
    prims = attrs[draw.indices]  # K×k×A
    del attrs
    visible = clip.frustum_cull(prims[..., CLIP], codes)
    if not visible.all():
        prims, codes = prims[visible], codes[visible]
    screen_linear = scene.shading.interpolation == "noperspective"
    if screen_linear:
        # A clipped vertex must get the value a screen-linear interpolation of the original
        # primitive has there: interpolate f·w in clip space and divide by w afterwards
        # (at clip parameter t the screen parameter is t·w_b / ((1 − t)·w_a + t·w_b)).
        prims = prims.copy()
        prims[..., 4:] *= prims[..., 3:4]
    if draw.primitive == "triangles":
        clipped = clip.clip_triangles(prims, codes)
    elif draw.primitive == "lines":
        clipped = clip.clip_lines(prims)
    else:
        clipped = clip.clip_points(prims, codes)
    verts = clipped.vertices
    flat = raster.interpolate_flat(prims)[clipped.source]  # the provoking vertex's values
    grad = grad_ok = None
    if draw.primitive == "triangles":
        grad, grad_ok = depth_gradients(prims[..., CLIP], viewport, st.depth_range)
        grad, grad_ok = grad[clipped.source], grad_ok[clipped.source]
    del prims
    if screen_linear:
        verts[..., 4:] /= verts[..., 3:4]
        flat[..., 4:] /= flat[..., 3:4]
    win = _window(verts, viewport, st.depth_range)
    return _Clipped(verts, win, flat, clipped.generated, grad, grad_ok)


#: What stage 3 hands on: the fragment chunks, the snapped vertices (P×k×2 fixed units),
#: the change of the vertices' weights per pixel along x and along y, per primitive (P×k
#: each; the same at every fragment of a primitive), and the overdraw the primitives must
#: have (:func:`overdraw`; 0 for lines and points).
_Rasterized = tuple[Iterator[_Chunk], Array, tuple[Array, Array], float]


def _triangles(c: _Clipped, draw: Draw, width: int, height: int, precision: Precision
               ) -> _Rasterized:
    """Stage 3 for triangles: snapping, back-face culling on the exact signed area
    (:func:`clip.signed_area2`; zero-area triangles go too), each polygon's facing for
    two-sided lighting from the same area (GL 2.1 §2.14.1, §3.5.1) and the edge-function
    loop, for the triangles kept."""
    bits, st = precision.subpixel_bits, draw.state
    assert bits is not None and precision.tie_rule is not None
    fixed = raster.snap(c.win[..., :2], bits)
    area2 = clip.signed_area2(fixed)
    keep = clip.backface_keep(area2, st.cull, st.front_face) & (area2 != 0)
    if not keep.all():
        sel = np.flatnonzero(keep)
        c.keep(sel)
        fixed, area2 = fixed[sel], area2[sel]
    c.face(~clip.front_facing(area2, st.front_face))
    setup = raster.setup_triangles(fixed, area2, bits)

    def chunks() -> Iterator[_Chunk]:
        for f in raster.triangle_fragment_chunks(setup, width, height, bits,
                                                 precision.tie_rule):
            yield _Chunk(f.prim, f.x, f.y, f.bary, (setup.dbary_dx, setup.dbary_dy))

    return chunks(), fixed, (setup.dbary_dx, setup.dbary_dy), overdraw(fixed, area2)


def overdraw(fixed: Array, area2: Array) -> float:
    """How many times over the triangles (P×3×2 fixed units) cover their bounding box, at
    least: their total area ``Σ|A₂|/2`` (``A₂`` twice the signed area, fixed units²) over
    the box's area (in the same units). Above 1 the triangles overlap somewhere,
    whatever their layout (pigeonhole): some pixels get several fragments. (The clipper
    has kept them inside the viewport.)"""
    if len(fixed) == 0:
        return 0.0
    lo, hi = raster.vertex_extremes(fixed)
    box = np.prod((hi.max(axis=0) - lo.min(axis=0)).astype(np.float64))
    return float(np.abs(area2).sum()) / 2 / box if box > 0 else 0.0


def _lines(c: _Clipped, draw: Draw, width: int, height: int, bits: int) -> _Rasterized:
    """Stage 3 for lines: snapping and the diamond-exit rule; the weights of the two ends
    are ``(1 − t, t)`` and change by ``∂t/∂(x, y) = d / |d|²`` per pixel."""
    fixed = raster.snap(c.win[..., :2], bits)
    lf = raster.rasterize_lines(fixed, width, height, draw.state.line_width, bits)
    snapped = fixed / raster.fixed_scale(bits)
    d = snapped[:, 1] - snapped[:, 0]
    dt = d / np.maximum((d * d).sum(axis=1, keepdims=True), 1e-300)  # ∂t/∂(x, y)
    dw_dx = np.stack([-dt[:, 0], dt[:, 0]], axis=1)
    dw_dy = np.stack([-dt[:, 1], dt[:, 1]], axis=1)
    chunk = _Chunk(lf.prim, lf.x, lf.y, raster.line_weights(lf.t), (dw_dx, dw_dy))
    return iter([chunk]), fixed, (dw_dx, dw_dy), 0.0


def _points(c: _Clipped, draw: Draw, width: int, height: int, precision: Precision
            ) -> _Rasterized:
    """Stage 3 for points: the square rule; every fragment takes the point's values."""
    bits = precision.subpixel_bits
    assert bits is not None and precision.tie_rule is not None
    pf = raster.rasterize_points(c.win[:, 0, :2], draw.state.point_size, width, height, bits,
                                 precision.tie_rule)
    ones = np.ones((len(pf.prim), 1))
    still = np.zeros((len(c.win), 1))  # a point's one weight does not change
    return (iter([_Chunk(pf.prim, pf.x, pf.y, ones, (still, still))]),
            raster.snap(c.win[..., :2], bits), (still, still), 0.0)


def _geometry(scene: Scene, draw: Draw, precision: Precision, hdr_max: float
              ) -> tuple[_Primitives, Primitives]:
    """Stages 1–3 for one draw: the primitives as the fragment stage needs them (fragments
    lazily, chunk by chunk), and as the rasterizer saw them."""
    W, H = scene.width, scene.height
    st = draw.state
    viewport = st.viewport or (0, 0, W, H)
    c = _clip_stage(scene, draw, viewport, hdr_max)
    bits = precision.subpixel_bits
    assert bits is not None
    if draw.primitive == "triangles":
        chunks, fixed, dw, over = _triangles(c, draw, W, H, precision)
    elif draw.primitive == "lines":
        chunks, fixed, dw, over = _lines(c, draw, W, H, bits)
    else:
        chunks, fixed, dw, over = _points(c, draw, W, H, precision)
    seen = Primitives(draw.primitive, c.win[..., :2], fixed, c.generated, st.line_width,
                      st.point_size, viewport)
    return _Primitives(c.verts, c.win, c.flat, chunks, dw, over, c.grad, c.grad_ok,
                       c.back_facing), seen


def _shade_chunk(scene: Scene, draw: Draw, prims: _Primitives, chunk: _Chunk,
                 variants: Sequence[Variant], hdr_max: float) -> tuple[Array, Array]:
    """Stage 4 for a chunk, at every variant: V×F×4 colours and V×F depths.

    Depth is affine in window space and clamped to the depth range (:class:`_Depth`);
    colours and the lighting varyings are interpolated as the case's interpolation mode
    says, at the centre moved by the variant's offset: ``λ + ∂λ/∂x·dx + ∂λ/∂y·dy``. The
    fragment stage depends on the sample position alone, so it runs once for the S
    distinct positions of the variants (the depth and colour variants sit at the centre),
    in one pass over S×F fragments (:func:`_fragments_at`); a variant's ``color`` is
    applied to its copy."""
    prim = chunk.prim
    offsets = _sample_offsets(variants)
    positions = list(dict.fromkeys(offsets))
    offset = np.array(positions, dtype=np.float64)[:, None, None, :]  # S×1×1×2
    # S×F×k: the weights at each sample position
    w = chunk.weights + chunk.dw_dx * offset[..., 0] + chunk.dw_dy * offset[..., 1]
    colours = _fragments_at(scene, draw, prims, prim, w, hdr_max)
    depth = _Depth(prims, chunk, sorted(draw.state.depth_range))
    zs = [depth.at(w[j], dx, dy) for j, (dx, dy) in enumerate(positions)]
    rgba = np.empty((len(variants), len(prim), 4))
    z = np.empty((len(variants), len(prim)))
    for i, v in enumerate(variants):
        j = positions.index(offsets[i])
        z[i] = zs[j]
        rgba[i] = colours[j] if v.color is None else v.color(colours[j].copy())
    return rgba, z


def _sample_offsets(variants: Sequence[Variant]) -> list[tuple[float, float]]:
    """Each variant's sample position, as its offset ``(dx, dy)`` in pixels from the pixel
    centre: where its fragment colours and depths are evaluated."""
    return [(v.dx, v.dy) for v in variants]


def _weights_at(chunk: _Chunk, dx: float, dy: float) -> Array:
    """The vertices' weights of a chunk's fragments at the sample moved by ``(dx, dy)``
    from the pixel centre, ``λ + ∂λ/∂x·dx + ∂λ/∂y·dy`` (the weights are affine in window
    space)."""
    return chunk.weights + chunk.dw_dx * dx + chunk.dw_dy * dy


def _chunk_depths(draw: Draw, prims: _Primitives, chunk: _Chunk,
                  offsets: Sequence[tuple[float, float]]) -> Array:
    """V×F window depths of a chunk's fragments at each variant's sample position
    (:class:`_Depth`), one evaluation per distinct position; the weights there are formed
    only where a depth is interpolated from them (lines, points, triangles without a
    depth plane)."""
    depth = _Depth(prims, chunk, sorted(draw.state.depth_range))
    zs = {o: depth.at(None if depth.fz is None else _weights_at(chunk, *o), *o)
          for o in dict.fromkeys(offsets)}
    return np.stack([zs[o] for o in offsets])


@dataclass
class _Winners:
    """Deferred shading's buffer: per variant and pixel, the fragment of the current draw
    that the pixel keeps so far — the last one, in primitive order, that passed every
    test — as its primitive (−1: none yet) and its vertices' weights at the pixel centre.
    Without blending a pixel's colour is that fragment's colour, whatever came before it,
    so only these fragments need the fragment stage.

    A variant whose fragments have passed exactly as the first variant's, chunk after
    chunk, keeps the same fragments: it has no buffer of its own (None) until a chunk
    first tells them apart, when it takes a copy of the first variant's."""

    prim: list[Array | None]  # per variant: N int64
    weights: list[Array | None]  # per variant: N×k

    @classmethod
    def empty(cls, variants: int, pixels: int, k: int) -> _Winners:
        none: list[Array | None] = [None] * (variants - 1)
        return cls([np.full(pixels, -1, dtype=np.int64), *none],
                   [np.zeros((pixels, k)), *none])

    def of(self, v: int) -> tuple[Array, Array]:
        """Variant ``v``'s primitives (N) and centre weights (N×k), by pixel."""
        prim, weights = self.prim[v], self.weights[v]
        if prim is None or weights is None:  # the first variant's
            prim, weights = self.prim[0], self.weights[0]
        assert prim is not None and weights is not None
        return prim, weights

    def keep(self, chunk: _Chunk, pixel: Array, passed: Array, scratch: Array) -> None:
        """Take a chunk's fragments that passed (V×F, ``pixel`` F): each pixel's last one
        replaces what it kept before (chunks come in primitive order). Variants whose
        fragments passed alike find the same last ones (:func:`last_fragments`, with the
        frame's ``scratch``)."""
        for v in range(1, len(passed)):
            if self.prim[v] is None and not np.array_equal(passed[v], passed[0]):
                self.prim[v], self.weights[v] = (a.copy() for a in self.of(0))
        seen: Array | None = None
        for v in range(len(passed)):
            if self.prim[v] is None:
                continue  # it keeps what the first variant keeps
            if seen is None or not np.array_equal(passed[v], seen):
                seen = passed[v]
                ok = np.flatnonzero(seen)
                last = ok[last_fragments(pixel[ok], scratch)]
                p, prim, weights = pixel[last], chunk.prim[last], chunk.weights[last]
            own_prim, own_weights = self.of(v)
            own_prim[p] = prim
            own_weights[p] = weights

    def at(self, prims: _Primitives, v: int, p: Array,
           offsets: Sequence[tuple[float, float]]) -> Array:
        """The weights of variant ``v``'s fragments at the pixels ``p`` at each sample
        moved by ``(dx, dy)`` from the centre (``offsets``, S), ``λ + ∂λ/∂x·dx + ∂λ/∂y·dy``
        (as :func:`_weights_at`, with the primitive's per-pixel change): S×F×k. The
        centre weights and the changes are gathered once for all S."""
        prim_v, weights_v = self.of(v)
        prim = prim_v[p]
        centre = weights_v[p]
        dw_dx, dw_dy = prims.dw[0][prim], prims.dw[1][prim]
        out = np.empty((len(offsets), *centre.shape))
        for j, (dx, dy) in enumerate(offsets):
            np.add(centre, dw_dx * dx, out=out[j])
            out[j] += dw_dy * dy
        return out


def _shade_winners(scene: Scene, draw: Draw, prims: _Primitives, winners: _Winners,
                   offsets: Sequence[tuple[float, float]], hdr_max: float
                   ) -> list[tuple[Array, Array]]:
    """Stage 4 for the fragments the pixels kept (:class:`_Winners`): per variant, the
    pixels it wrote and their linear colours, at its sample position. The first variant's
    fragments (the pixel centre's) go through the fragment stage at every distinct sample
    position in one pass (:func:`_fragments_at`, S×F); the same primitive at the same pixel
    and position has the same colour, so a variant that kept the same fragment takes it
    from there, and only the fragments another variant kept instead are shaded apart. A
    variant that kept the first variant's fragments everywhere shares that position's
    colours (the same array)."""
    positions = list(dict.fromkeys(offsets))
    base = winners.of(0)[0]
    p0 = np.flatnonzero(base >= 0)
    w = winners.at(prims, 0, p0, positions)  # S×F×k
    at_positions = (_fragments_at(scene, draw, prims, base[p0], w, hdr_max) if len(p0)
                    else np.zeros((len(positions), 0, 4)))
    pixels, owns, rows_prim, rows_w = [], [], [], []
    for v, offset in enumerate(offsets):
        prim = winners.of(v)[0]
        p = p0 if prim is base else np.flatnonzero(prim >= 0)
        own = None if prim is base else prim[p] != base[p]  # None: none of its own
        pixels.append(p)
        owns.append(own)
        if own is not None:
            rows_prim.append(prim[p[own]])
            rows_w.append(winners.at(prims, v, p[own], [offset])[0])
    rows = np.concatenate(rows_prim) if rows_prim else np.zeros(0, dtype=np.int64)
    apart = (_fragments_at(scene, draw, prims, rows, np.concatenate(rows_w)[None], hdr_max)[0]
             if len(rows) else np.zeros((0, 4)))
    own_rgba = iter(np.split(apart, np.cumsum([len(r) for r in rows_prim])[:-1]))
    row = np.full(len(base), -1, dtype=np.int64)  # pixel → its row among p0
    row[p0] = np.arange(len(p0))
    out = []
    for offset, p, own in zip(offsets, pixels, owns, strict=True):
        at_offset = at_positions[positions.index(offset)]
        if own is None:
            out.append((p, at_offset))
            continue
        rgba = np.empty((len(p), 4))
        rgba[~own] = at_offset[row[p[~own]]]
        rgba[own] = next(own_rgba)
        out.append((p, rgba))
    return out


def _store_winners(scene: Scene, draw: Draw, prims: _Primitives, fb: Framebuffer,
                   winners: _Winners, variants: Sequence[Variant], hdr_max: float) -> None:
    """The colours of the fragments the pixels kept (:func:`_shade_winners`) into ``fb``,
    as a fragment that passed every test stores its colour without blending: a variant's
    ``color`` applied to its copy, encoded, kept as the buffer keeps values, through the
    colour mask (the disabled channels stay: glColorMask, GL 2.1 §4.2.2)."""
    mask = np.asarray(draw.state.color_mask)
    if not mask.any():
        return
    shaded = _shade_winners(scene, draw, prims, winners, _sample_offsets(variants), hdr_max)
    kept: dict[int, Array] = {}  # id of a shared colour array → its stored values
    for v, (variant, (p, rgba)) in enumerate(zip(variants, shaded, strict=True)):
        if variant.color is not None:
            stored = fb.store(fb.encode(variant.color(rgba.copy())))
        elif id(rgba) in kept:  # the same colours as an earlier variant's: stored alike
            stored = kept[id(rgba)]
        else:
            stored = kept[id(rgba)] = fb.store(fb.encode(rgba))
        fb.color[v, p] = stored if mask.all() else np.where(mask, stored, fb.color[v, p])


def _defers(scene: Scene, draw: Draw, prims: _Primitives) -> bool:
    """Whether a draw is shaded deferred (:func:`_deferred`) rather than fragment by
    fragment (:func:`_forward`); both make the same frame. Never under blending, which
    reads every fragment's colour. Otherwise where it saves work: where the triangles must
    overlap (:func:`overdraw` above 1), so that some fragments are hidden or overdrawn
    and need no shading; elsewhere shading every fragment costs less than keeping the
    per-pixel buffer of :class:`_Winners`."""
    return not draw.state.blend.enabled and prims.overdraw > 1.0


def _tests(draw: Draw, variants: Sequence[Variant]) -> tuple[DrawState, Array]:
    """What stage 5 needs of a draw: its tests, blending and colour mask, and how far each
    variant's depth test moves the fragment's depth (V)."""
    return (DrawState(draw.state.depth, draw.state.stencil, draw.state.blend,
                      draw.state.color_mask), np.array([v.depth_slack for v in variants]))


def _forward(scene: Scene, draw: Draw, prims: _Primitives, fb: Framebuffer,
             variants: Sequence[Variant], hdr_max: float) -> Iterator[tuple[Array, Array]]:
    """Stages 4–5 for a draw, chunk by chunk: every fragment is shaded
    (:func:`_shade_chunk`) and goes through the tests, blending and into the buffers.
    Yields each chunk's pixels (F) and which fragments were written (V×F)."""
    ds, depth_slack = _tests(draw, variants)
    for chunk in prims.chunks:
        rgba, z = _shade_chunk(scene, draw, prims, chunk, variants, hdr_max)
        pixel = chunk.y * scene.width + chunk.x
        yield pixel, write_fragments(fb, pixel, rgba, z, ds, depth_slack)


def _deferred(scene: Scene, draw: Draw, prims: _Primitives, fb: Framebuffer,
              variants: Sequence[Variant], hdr_max: float) -> Iterator[tuple[Array, Array]]:
    """Stages 4–5 for a draw without blending, shading deferred: visibility first — the
    stencil and depth tests, on depths alone (no test reads a colour) — then the fragment
    stage for the fragment each pixel keeps (:class:`_Winners`, :func:`_store_winners`).
    The fragments still meet the tests in primitive order (docs/design.md §2.5), so the
    frame is the one :func:`_forward` makes; the fragments hidden or overdrawn are never
    shaded. Yields as :func:`_forward`."""
    ds, depth_slack = _tests(draw, variants)
    offsets = _sample_offsets(variants)
    winners = _Winners.empty(len(variants), fb.color.shape[1], prims.verts.shape[1])
    for chunk in prims.chunks:
        z = _chunk_depths(draw, prims, chunk, offsets)
        pixel = chunk.y * scene.width + chunk.x
        passed = write_fragments(fb, pixel, None, z, ds, depth_slack)
        winners.keep(chunk, pixel, passed, fb.scratch)
        yield pixel, passed
    _store_winners(scene, draw, prims, fb, winners, variants, hdr_max)


def _fragments_at(scene: Scene, draw: Draw, prims: _Primitives, prim: Array, w: Array,
                  hdr_max: float) -> Array:
    """The fragment stage (:func:`_fragment_stage`) of fragments of the primitives ``prim``
    (F) with their vertices' weights ``w`` at S sample positions (S×F×k): S×F×4 colours.
    Each fragment's colour depends on its own row alone, so the S·F rows go through the
    interpolation and the lighting as one array."""
    s, f = w.shape[:2]
    mode = scene.shading.interpolation
    two_sided = scene.shading.two_sided and prims.back_facing is not None
    back = np.tile(prims.back_facing[prim], s) if two_sided else None
    if _reads_color(scene, draw):
        flat_color = prims.flat[prim, COLOR] if mode == "flat" else None
        varyings = _interpolate(mode, w, prims.inv_w[prim], prims.varyings(prim), flat_color)
        rows = varyings.reshape(s * f, varyings.shape[-1])  # sample-major: row j·F + i
    else:  # position and normal alone, each column as it would be among all of them
        smooth = "smooth" if mode == "flat" else mode  # flat concerns the colour only
        geometric = _interpolate(smooth, w, prims.inv_w[prim], prims.varyings(prim, 4), None)
        rows = np.zeros((s * f, 4 + geometric.shape[-1]))  # the colour, never read, 0
        rows[:, 4:] = geometric.reshape(s * f, geometric.shape[-1])
    rgba = _fragment_stage(scene, draw, rows, hdr_max, back)
    return rgba.reshape(s, f, 4)


def _reads_color(scene: Scene, draw: Draw) -> bool:
    """Whether the fragment stage reads the interpolated colour: unlit and per-vertex lit
    fragments take it as their colour; lit per fragment, only the material colours that
    glColorMaterial makes follow it do (GL 2.1 §2.14.3) — with none tracked, the lit
    colour and its alpha (the diffuse material's) come from position and normal alone."""
    tracked = COLOR_MATERIAL_TRACKS[scene.shading.color_material]
    return not _lit_per_fragment(scene, draw) or bool(tracked)


class _Depth:
    """Window depth of a chunk's fragments at the pixel centre moved by (ox, oy).

    Triangles: the exact depth plane (:func:`depth_gradients`) through the first vertex's
    window position and depth, evaluated at the unsnapped sample position — GL interpolates
    z linearly in window space over the primitive (OpenGL 4.6 §14.6.1), and a vertex the
    clipper made keeps the depth of its exact clip-space intersection. Lines and points,
    and triangles without a plane: the screen-space weights ``w`` of their vertices' depths.
    The depth is clamped to the depth range ``[lo, hi]``. What does not depend on the
    sample is worked out once per chunk."""

    def __init__(self, prims: _Primitives, chunk: _Chunk, depth_range: list[float]) -> None:
        prim = chunk.prim
        self.lo, self.hi = depth_range
        self.ok: Array | None = None
        self.fz: Array | None = None  # F×k×1 vertex depths, where some fragment needs them
        if prims.depth_grad is not None and prims.depth_ok is not None:
            x0, y0, z0, gx, gy = (a[prim] for a in prims.depth_planes)
            self.gx, self.gy, self.ok = gx, gy, prims.depth_ok[prim]
            self.centre = z0 + gx * (chunk.x + 0.5 - x0) + gy * (chunk.y + 0.5 - y0)
        if self.ok is None or not self.ok.all():
            self.fz = prims.win[prim, :, 2][..., None]

    def at(self, w: Array | None, ox: float, oy: float) -> Array:
        """The clamped depth at the sample moved by ``(ox, oy)``, with weights ``w`` there
        (None where no fragment needs them: :attr:`fz` None)."""
        return np.clip(self._unclamped(w, ox, oy), self.lo, self.hi)

    def _unclamped(self, w: Array | None, ox: float, oy: float) -> Array:
        if self.ok is None:  # lines and points
            assert self.fz is not None and w is not None
            return raster.weighted_sum(w, self.fz)[:, 0]
        plane = self.centre + self.gx * ox + self.gy * oy
        if self.fz is None:  # every triangle has its plane
            return plane
        assert w is not None
        return np.where(self.ok, plane, raster.weighted_sum(w, self.fz)[:, 0])


def _check_precision(precision: Precision) -> None:
    if precision.subpixel_bits is None or precision.tie_rule is None:
        raise ValueError(f"the reference rasterizes with fixed subpixel bits and a known tie "
                         f"rule; got {precision.describe()}")


def render(case: Case, precision: Precision = GL,
           variants: Sequence[Variant] = CENTRE) -> Rendering:
    """Render ``case`` with the reference pipeline, rasterizing with ``precision`` (GL's
    by default: 8 subpixel bits, ``left-bottom``), once per variant (the pixel centre by
    default); the first variant gives the frame."""
    _check_precision(precision)
    t0 = time.perf_counter()
    scene = resolve(case)
    out = case.output
    W, H = out.width, out.height
    fb = Framebuffer.cleared(out, len(variants))
    written = np.zeros(W * H, dtype=bool)
    hdr_max = _hdr_max(scene)
    seen: list[Primitives] = []
    for draw in scene.draws:
        prims, rasterized = _geometry(scene, draw, precision, hdr_max)
        seen.append(rasterized)
        stages = _deferred if _defers(scene, draw, prims) else _forward
        for pixel, passed in stages(scene, draw, prims, fb, variants, hdr_max):
            if any(draw.state.color_mask):
                written[pixel[passed[0]]] = True

    def top_down(a: Array, *trail: int) -> Array:
        return a.reshape(-1, H, W, *trail)[:, ::-1].copy()

    colors, depths = top_down(fb.color, 4), top_down(fb.depth)
    frame = Frame(
        color=colors[0].astype(np.float32),
        encoding=out.encoding,
        depth=depths[0].astype(np.float32),
        stencil=top_down(fb.stencil[:1])[0].astype(np.uint8),
        meta={"renderer": "renderconf reference", **precision.as_dict(),
              "format": out.format, "seconds": time.perf_counter() - t0},
    )
    return Rendering(frame, colors, depths, top_down(written)[0], seen)
