"""Stage 5 — visibility tests and blending.

Each fragment that leaves the fragment shader meets, in GL's order (OpenGL 4.6 §17.3):

1. the **stencil test** — ``(ref & mask) FUNC (stencil & mask)``;
2. the **depth test** — ``z_fragment FUNC z_buffer`` (the Z-buffer), on values in the
   depth buffer's format: the fragment's depth is converted to it first (:func:`store_depth`),
   so that two fragments of one depth tie exactly and ``less`` keeps the first;
3. the stencil update: ``fail`` if the stencil test failed, else ``depth_fail`` if the
   depth test failed, else ``pass``, written through ``write_mask``;
4. the depth write, when the depth test is on, passed, and writes are enabled;
5. **blending** ``result = src·F_src ⊕ dst·F_dst`` (⊕ the blend equation), then the write
   through the colour mask.

Fragments of one draw must meet the buffers in primitive order. Rather than loop over
fragments, the fragments of a draw are sorted by pixel (stably, so primitive order is kept)
and processed in *layers*: layer k holds the k-th fragment of every pixel, at most one per
pixel, so each layer is one vectorised step and the loop runs only as many times as the
deepest pixel is covered.

Every buffer here carries a leading *variant* axis V: the same fragments evaluated at
slightly moved sample positions (the reference's tolerance model, docs/precision.md) go
through the tests side by side, since a moved sample can change a depth test's outcome.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from renderconf.model.case import BlendState, DepthState, Output, StencilState
from renderconf.reference_impl import color

Array = np.ndarray


def compare(func: str, a: Array, b: Array) -> Array:
    """``a FUNC b`` for the eight GL comparison functions."""
    if func == "never":
        return np.zeros(np.broadcast(a, b).shape, dtype=bool)
    if func == "always":
        return np.ones(np.broadcast(a, b).shape, dtype=bool)
    ops = {"less": np.less, "lequal": np.less_equal, "equal": np.equal,
           "greater": np.greater, "gequal": np.greater_equal, "notequal": np.not_equal}
    return ops[func](a, b)


def stencil_op(op: str, s: Array, ref: int) -> Array:
    """The new stencil value for an 8-bit buffer (OpenGL 4.6 §17.3.3): ``incr``/``decr``
    saturate at 255/0, the ``_wrap`` forms wrap around, ``invert`` flips every bit."""
    s = s.astype(np.int64)
    if op == "keep":
        return s
    if op == "zero":
        return np.zeros_like(s)
    if op == "replace":
        return np.full_like(s, ref)
    if op == "incr":
        return np.minimum(s + 1, 255)
    if op == "decr":
        return np.maximum(s - 1, 0)
    if op == "invert":
        return 255 - s
    if op == "incr_wrap":
        return (s + 1) % 256
    return (s - 1) % 256  # decr_wrap


def blend_factor(name: str, src: Array, dst: Array, constant: Array) -> Array:
    """The RGBA blend factor called ``name`` (OpenGL 4.6 Table 17.2); only the factor
    asked for is computed."""
    if name == "src_alpha_saturate":
        f = np.minimum(src[..., 3:4], 1 - dst[..., 3:4])
        return np.concatenate([f, f, f, np.ones_like(f)], axis=-1)
    return _BLEND_FACTORS[name](src, dst, constant, np.ones_like(src))


#: name → ``(src, dst, constant, one) ↦`` the factor of OpenGL 4.6 Table 17.2, RGBA
#: (``one``: ones shaped like ``src``, so that every factor has its shape).
_BLEND_FACTORS: dict[str, Callable[[Array, Array, Array, Array], Array]] = {
    "zero": lambda s, d, c, one: 0 * one,
    "one": lambda s, d, c, one: one,
    "src_color": lambda s, d, c, one: s,
    "one_minus_src_color": lambda s, d, c, one: 1 - s,
    "dst_color": lambda s, d, c, one: d,
    "one_minus_dst_color": lambda s, d, c, one: 1 - d,
    "src_alpha": lambda s, d, c, one: s[..., 3:4] * one,
    "one_minus_src_alpha": lambda s, d, c, one: (1 - s[..., 3:4]) * one,
    "dst_alpha": lambda s, d, c, one: d[..., 3:4] * one,
    "one_minus_dst_alpha": lambda s, d, c, one: (1 - d[..., 3:4]) * one,
    "constant_color": lambda s, d, c, one: c * one,
    "one_minus_constant_color": lambda s, d, c, one: (1 - c) * one,
    "constant_alpha": lambda s, d, c, one: c[3] * one,
    "one_minus_constant_alpha": lambda s, d, c, one: (1 - c[3]) * one,
}


def blend_equation(name: str, s: Array, d: Array, fs: Array, fd: Array) -> Array:
    """``add``: s·F_s + d·F_d; ``subtract``: s·F_s − d·F_d; ``reverse_subtract``:
    d·F_d − s·F_s; ``min``/``max``: of s and d, factors ignored."""
    if name == "add":
        return s * fs + d * fd
    if name == "subtract":
        return s * fs - d * fd
    if name == "reverse_subtract":
        return d * fd - s * fs
    if name == "min":
        return np.minimum(s, d)
    return np.maximum(s, d)


def blend(src: Array, dst: Array, state: BlendState) -> Array:
    """Blend ``src`` onto ``dst`` (both RGBA in the blending space), with separate
    alpha factors and equation when the state gives them."""
    const = np.asarray(state.constant, dtype=np.float64)
    rgb = blend_equation(state.equation, src, dst,
                         blend_factor(state.src, src, dst, const),
                         blend_factor(state.dst, src, dst, const))
    alpha = blend_equation(state.equation_alpha or state.equation, src, dst,
                           blend_factor(state.src_alpha or state.src, src, dst, const),
                           blend_factor(state.dst_alpha or state.dst, src, dst, const))
    return np.concatenate([rgb[..., :3], alpha[..., 3:4]], axis=-1)


#: Bits of the fixed-point depth formats.
DEPTH_BITS: dict[str, int] = {"unorm24": 24, "unorm16": 16}


def store_depth(z: Array, depth_format: str) -> Array:
    """What a depth buffer of ``depth_format`` keeps of window depth ``z`` (as float64).

    ``float32`` (a 32F buffer): ``z`` rounded to float32. ``unorm24``/``unorm16``: ``z``
    clamped to [0, 1] and converted to the fixed-point code ``k = round(z·(2ⁿ − 1))``
    (OpenGL 4.6 §2.3.5.2), kept as ``k / (2ⁿ − 1)``: that map is strictly increasing in k,
    so comparing stored values is comparing the integer codes."""
    if depth_format == "float32":
        return np.asarray(z, dtype=np.float32).astype(np.float64)
    top = float((1 << DEPTH_BITS[depth_format]) - 1)
    return np.rint(np.clip(z, 0.0, 1.0) * top) / top


def depth_test(func: str, z: Array, stored: Array, slack: Array | None) -> Array:
    """``z FUNC stored`` for V×F fragment depths (already in the buffer's format) against
    V×F stored depths. ``slack`` (V, or None) moves each variant's fragment depth before the
    test (the tolerance variants, docs/precision.md), except where the two are exactly equal:
    a tie in the buffer's format comes from one and the same depth, which a correct
    renderer reproduces exactly."""
    if slack is None:
        return compare(func, z, stored)
    moved = np.where(z == stored, z, z + slack[:, None])
    return compare(func, moved, stored)


def layer_ranks(pixel: Array) -> tuple[Array, Array]:
    """Stable order of fragments by pixel, and each fragment's rank among those of its pixel
    (0 for the first fragment a pixel gets)."""
    order = np.argsort(pixel, kind="stable")
    p = pixel[order]
    starts = np.r_[0, np.flatnonzero(p[1:] != p[:-1]) + 1]
    first = np.repeat(starts, np.diff(np.r_[starts, len(p)]))
    rank = np.arange(len(p)) - first
    return order, rank


def last_fragments(pixel: Array, scratch: Array) -> Array:
    """The index of each pixel's last fragment (the largest index ``i`` with
    ``pixel[i] = p``), in fragment order: the fragments ``i`` that are their pixel's
    largest index. ``scratch`` holds −1 for every pixel (at least ``max(pixel) + 1``
    entries, :meth:`Framebuffer.scratch`); only the entries of ``pixel`` are touched, and
    they are left −1 again, so that one buffer serves a whole frame, chunk after chunk,
    in time that grows with the fragments, not with the frame."""
    index = np.arange(len(pixel))
    np.maximum.at(scratch, pixel, index)
    last = np.flatnonzero(scratch[pixel] == index)
    scratch[pixel] = -1
    return last


def layers(pixel: Array) -> list[Array]:
    """The fragments (indices into ``pixel``) in layers: layer k holds each pixel's k-th
    fragment (:func:`layer_ranks`), by pixel; no pixel appears twice in a layer, and a
    pixel's fragments come in primitive order from one layer to the next."""
    order, rank = layer_ranks(pixel)
    by_rank = np.argsort(rank, kind="stable")  # within a rank: still by pixel
    bounds = np.cumsum(np.bincount(rank))
    return np.split(order[by_rank], bounds[:-1])


@dataclass
class Framebuffer:
    """Colour (stored as the output says: encoded, and 8-bit-quantised for ``unorm8``),
    depth and stencil; each with the leading variant axis, pixels flattened (y-up rows)."""

    color: Array  # V×N×4 float64
    depth: Array  # V×N float64, values the depth format can hold (:func:`store_depth`)
    stencil: Array  # V×N int64
    output: Output
    scratch: Array = field(init=False)  # N int64, −1: :func:`last_fragments`' buffer

    def __post_init__(self) -> None:
        self.scratch = np.full(self.color.shape[1], -1, dtype=np.int64)

    @classmethod
    def cleared(cls, output: Output, variants: int) -> Framebuffer:
        n = output.width * output.height
        clear = color.encode(np.asarray(output.clear_color, dtype=np.float64)[None],
                             output.encoding, output.gamma)
        clear_depth = store_depth(np.float64(output.clear_depth), output.depth_format)
        # a zero stencil comes zeroed from the allocator: no pass over it, and the pages
        # of a variant no stencil operation writes are never touched
        stencil = (np.zeros((variants, n), dtype=np.int64) if output.clear_stencil == 0
                   else np.full((variants, n), output.clear_stencil, dtype=np.int64))
        fb = cls(np.empty((variants, n, 4)), np.full((variants, n), clear_depth), stencil,
                 output)
        fb.color[:] = fb.store(clear)  # every pixel of every variant: the clear colour
        return fb

    def store(self, encoded: Array) -> Array:
        """What the buffer keeps of an encoded value: float32 as is; ``unorm8`` clamped to
        [0, 1] and quantised to 8 bits."""
        if self.output.format == "unorm8":
            return color.quantize_unorm8(encoded).astype(np.float64) / 255.0
        return encoded

    def encode(self, linear: Array) -> Array:
        """The output's encoding of linear colours (:func:`color.encode`). A linear buffer
        takes them as they are: no copy, as nothing here writes to the result."""
        if self.output.encoding == "linear":
            return linear
        return color.encode(linear, self.output.encoding, self.output.gamma)

    def decode(self, encoded: Array) -> Array:
        """Linear colours from the stored ones (:func:`color.decode`), as :meth:`encode`."""
        if self.output.encoding == "linear":
            return encoded
        return color.decode(encoded, self.output.encoding, self.output.gamma)


@dataclass(frozen=True)
class DrawState:
    depth: DepthState
    stencil: StencilState
    blend: BlendState
    color_mask: tuple[bool, bool, bool, bool]


def write_fragments(fb: Framebuffer, pixel: Array, rgba: Array | None, z: Array,
                    state: DrawState, depth_slack: Array | None = None) -> Array:
    """Run a draw's fragments (in primitive order) through the tests and into ``fb``.

    ``pixel`` F (flattened index), ``rgba`` V×F×4 linear colour, ``z`` V×F window depth;
    ``depth_slack`` (V) how far each variant's depth test moves the fragment's depth
    (:func:`depth_test`). Returns V×F bool: which fragments were written (passed every
    test). With ``rgba`` None the tests, the stencil and the depth writes run and the
    colour buffer is left alone: without blending no test reads a colour, so the caller
    may shade afterwards only the fragments that a pixel keeps (deferred shading).
    """
    passed_all = np.zeros(z.shape, dtype=bool)
    if len(pixel) == 0:
        return passed_all
    if not (state.stencil.test or state.depth.test or state.blend.enabled):
        # nothing reads the buffers: each pixel simply keeps its last fragment
        passed_all[:] = True
        if rgba is None:
            return passed_all
        last = last_fragments(pixel, fb.scratch)
        p = pixel[last]
        stored = fb.store(fb.encode(rgba[:, last]))
        mask = np.asarray(state.color_mask)
        fb.color[:, p] = stored if mask.all() else np.where(mask, stored, fb.color[:, p])
        return passed_all
    z = store_depth(z, fb.output.depth_format)
    for sel in layers(pixel):
        src = None if rgba is None else rgba[:, sel]
        passed_all[:, sel] = _write_layer(fb, pixel[sel], src, z[:, sel], state, depth_slack)
    return passed_all


def _write_layer(fb: Framebuffer, p: Array, src: Array | None, zf: Array,
                 state: DrawState, depth_slack: Array | None) -> Array:
    """One layer of fragments (no pixel twice, :func:`layers`) through the stencil test,
    the depth test (with its stencil operations and depth write) and into the colour
    buffer, blended and through the colour mask where they passed (not with ``src``
    None: the colours come later). Returns V×n passed."""
    st = state.stencil
    ok = np.ones(zf.shape, dtype=bool)
    if st.test:
        s_buf = fb.stencil[:, p]
        s_ok = compare(st.func, st.ref & st.read_mask, s_buf & st.read_mask)
    else:
        s_ok = ok
    d_ok = (depth_test(state.depth.func, zf, fb.depth[:, p], depth_slack)
            if state.depth.test else ok)
    if st.test:
        new = np.where(~s_ok, stencil_op(st.fail, s_buf, st.ref),
                       np.where(~d_ok, stencil_op(st.depth_fail, s_buf, st.ref),
                                stencil_op(st.pass_, s_buf, st.ref)))
        fb.stencil[:, p] = (s_buf & ~st.write_mask & 255) | (new & st.write_mask)
    passed = s_ok & d_ok
    if state.depth.test and state.depth.write:
        _store_passed(fb.depth, p, passed, zf)
    if src is None:
        return passed
    mask = np.asarray(state.color_mask)
    _store_passed(fb.color, p, passed, _shade_into(fb, p, src, state.blend),
                  None if mask.all() else mask)
    return passed


def _store_passed(buf: Array, p: Array, passed: Array, values: Array,
                  mask: Array | None = None) -> None:
    """``buf[v, p[i]] ← values[v, i]`` for every (variant, fragment) pair that ``passed``
    (V×n; ``p`` holds no pixel twice), one variant at a time; with a colour ``mask`` (4
    bool) only the enabled channels change (glColorMask, GL 2.1 §4.2.2)."""
    if passed.all():  # every fragment writes, at every variant
        buf[:, p] = values if mask is None else np.where(mask, values, buf[:, p])
        return
    for v in range(len(buf)):
        i = np.flatnonzero(passed[v])
        target = p[i]
        new = values[v][i]
        buf[v][target] = new if mask is None else np.where(mask, new, buf[v][target])


def _shade_into(fb: Framebuffer, p: Array, src_linear: Array, state: BlendState) -> Array:
    """The value a fragment leaves in the colour buffer, before the colour mask: blended
    in linear light (decode the destination, blend, encode — an sRGB framebuffer) or in
    encoded values (encode the source, blend with the stored value)."""
    clamp = fb.output.format == "unorm8"
    if not state.enabled:
        return fb.store(fb.encode(src_linear))
    dst_stored = fb.color[:, p]
    if state.space == "linear":
        src, dst = src_linear, fb.decode(dst_stored)
        if clamp:
            src = np.clip(src, 0.0, 1.0)
        out = blend(src, dst, state)
        return fb.store(fb.encode(np.clip(out, 0.0, 1.0) if clamp else out))
    src = fb.encode(src_linear)
    if clamp:
        src = np.clip(src, 0.0, 1.0)
    out = blend(src, dst_stored, state)
    return fb.store(np.clip(out, 0.0, 1.0) if clamp else out)
