"""Stage 5, visibility and blending: the eight depth functions, depth writes,
interpenetrating triangles, stencil masking and operations, blend equations and factors,
blending in linear versus encoded space, 8-bit storage — every expected value by hand."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from casebuild import lit, make_case, mesh, win_mesh, yup
from oracle import expected_of

FULL = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
QUAD_IDX = [[0, 1, 2], [0, 2, 3]]


def quad(z_ndc: float = 0.0, color: tuple[float, ...] = (1, 1, 1, 1),
         rect: list[list[float]] | None = None, copies: int = 1, **state: Any) -> dict[str, Any]:
    """A constant-depth quad (NDC rectangle, default the whole frame), drawn ``copies``
    times in one draw."""
    pos = [[x, y, z_ndc, 1.0] for x, y in (rect or FULL)]
    return mesh(pos, color=color, indices=QUAD_IDX * copies, **state)


def rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def frame(*meshes: dict[str, Any], size: int = 8, **kw: Any):
    return expected_of(make_case(*meshes, width=size, height=size, stage="visibility", **kw),
                  tolerances=False)


# --------------------------------------------------------------------------------------
# Depth
# --------------------------------------------------------------------------------------

RED, GREEN = (1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0)
# z_ndc = 0 → window depth 0.5; −0.5 → 0.25; 0.5 → 0.75 (depth range [0, 1])
Z_NDC = {0.25: -0.5, 0.5: 0.0, 0.75: 0.5}
FUNCS: dict[str, Any] = {
    "never": lambda a, b: False, "always": lambda a, b: True,
    "less": lambda a, b: a < b, "lequal": lambda a, b: a <= b,
    "equal": lambda a, b: a == b, "notequal": lambda a, b: a != b,
    "greater": lambda a, b: a > b, "gequal": lambda a, b: a >= b,
}


@pytest.mark.parametrize("func", list(FUNCS))
@pytest.mark.parametrize("z2", [0.25, 0.5, 0.75])
def test_depth_functions(func: str, z2: float) -> None:
    """Red covers the left ¾ at depth 0.5 (test always); green then covers the right ¾ at
    depth z2 with ``func``. In the overlap green wins iff func(z2, 0.5); on the right
    quarter it meets the cleared depth 1.0."""
    red = quad(0.0, RED, rect(-1, -1, 0.5, 1), depth={"test": True, "func": "always"})
    green = quad(Z_NDC[z2], GREEN, rect(-0.5, -1, 1, 1), depth={"test": True, "func": func})
    img = yup(frame(red, green).color)
    overlap = GREEN if FUNCS[func](z2, 0.5) else RED
    right = GREEN if FUNCS[func](z2, 1.0) else (0.0, 0.0, 0.0, 1.0)
    # 8 columns: red 0..5, green 2..7; overlap 2..5, green alone 6..7
    np.testing.assert_array_equal(img[:, 0:2], np.broadcast_to(RED, (8, 2, 4)))
    np.testing.assert_array_equal(img[:, 2:6], np.broadcast_to(overlap, (8, 4, 4)))
    np.testing.assert_array_equal(img[:, 6:8], np.broadcast_to(right, (8, 2, 4)))


def test_depth_write_mask_off_leaves_the_depth_buffer() -> None:
    first = quad(-0.5, RED, depth={"test": True, "func": "less", "write": False})
    f = frame(first)
    assert f.depth is not None
    np.testing.assert_array_equal(f.depth, 1.0)  # still the cleared value
    np.testing.assert_array_equal(f.color[..., :3], np.broadcast_to(RED[:3], (8, 8, 3)))
    # so a farther quad drawn after it with LESS still passes (0.75 < 1.0), and with
    # writes on stores its depth
    f = frame(first, quad(0.5, GREEN, depth={"test": True, "func": "less"}))
    np.testing.assert_array_equal(f.color[..., :3], np.broadcast_to(GREEN[:3], (8, 8, 3)))
    np.testing.assert_allclose(f.depth, 0.75, atol=1e-7)


def test_interpenetrating_triangles_split_where_depths_are_equal() -> None:
    """Red: the plane z_ndc = 0 (depth 0.5). Green, drawn after with LESS: the plane
    z_ndc = 0.5·x + 0.25·y − 0.125 over the whole frame. Green is in front exactly where
    0.5·x + 0.25·y < 0.125 at the pixel centre (never equal at a centre of a 16×16 frame:
    that needs 4i + 2j + 3 = 56, odd = even)."""
    size = 16

    def z(x: float, y: float) -> float:
        return 0.5 * x + 0.25 * y - 0.125

    red = quad(0.0, RED, depth={"test": True, "func": "less"})
    green = mesh([[x, y, z(x, y), 1.0] for x, y in FULL], color=GREEN, indices=QUAD_IDX,
                 depth={"test": True, "func": "less"})
    img = yup(frame(red, green, size=size).color)
    j, i = np.mgrid[0:size, 0:size]
    x = (2 * i + 1) / size - 1
    y = (2 * j + 1) / size - 1
    front = z(x, y) < 0
    assert 0 < front.sum() < size * size
    np.testing.assert_array_equal(img[..., 1] == 1.0, front)
    np.testing.assert_array_equal(img[..., 0] == 1.0, ~front)


# --------------------------------------------------------------------------------------
# Stencil
# --------------------------------------------------------------------------------------

def test_stencil_masking() -> None:
    # first draw writes 1 into the stencil over the window rectangle [2, 6] × [1, 5]
    # (NDC [−0.5, 0.5] × [−0.75, 0.25] on 8×8) without touching colour; the second, the
    # whole frame in green, passes only where the stencil equals 1
    mask = quad(0.0, RED, rect(-0.5, -0.75, 0.5, 0.25), color_mask=[False] * 4,
                stencil={"test": True, "func": "always", "ref": 1, "pass": "replace"})
    fill = quad(0.0, GREEN, stencil={"test": True, "func": "equal", "ref": 1})
    f = frame(mask, fill)
    inside = {(i, j) for i in range(2, 6) for j in range(1, 5)}
    assert lit(f.color, 1) == inside
    assert lit(f.color, 0) == set()
    assert f.stencil is not None
    st = yup(f.stencil)
    assert {(i, j) for j, i in zip(*np.nonzero(st == 1), strict=True)} == inside
    assert set(np.unique(st).tolist()) == {0, 1}


@pytest.mark.parametrize(("clear", "op", "copies", "expected"), [
    (254, "incr", 3, 255),  # saturates: 254 → 255 → 255 → 255
    (254, "incr_wrap", 3, 1),  # 255 → 0 → 1
    (1, "decr", 3, 0),  # 0 → 0 → 0
    (1, "decr_wrap", 3, 254),  # 0 → 255 → 254
    (0x0F, "invert", 1, 0xF0),
    (0x0F, "invert", 2, 0x0F),
    (77, "zero", 1, 0),
    (77, "keep", 2, 77),
    (77, "replace", 1, 9),
])
def test_stencil_ops(clear: int, op: str, copies: int, expected: int) -> None:
    q = quad(copies=copies, stencil={"test": True, "func": "always", "ref": 9, "pass": op})
    f = frame(q, output={"clear_stencil": clear})
    assert f.stencil is not None
    np.testing.assert_array_equal(f.stencil, expected)


def test_stencil_fail_depth_fail_and_write_mask() -> None:
    # stencil test fails (never): the fail op runs
    f = frame(quad(stencil={"test": True, "func": "never", "ref": 7, "fail": "replace"}))
    np.testing.assert_array_equal(f.stencil, 7)
    assert not np.any(f.color[..., :3])  # and nothing is drawn
    # stencil passes, depth fails: the depth_fail op runs
    f = frame(quad(depth={"test": True, "func": "never"},
                   stencil={"test": True, "func": "always", "depth_fail": "incr",
                            "pass": "zero"}), output={"clear_stencil": 5})
    np.testing.assert_array_equal(f.stencil, 6)
    # write mask 0x0F: invert 0x00 → 0xFF, of which only the low nibble is written
    f = frame(quad(stencil={"test": True, "func": "always", "pass": "invert",
                            "write_mask": 0x0F}), output={"clear_stencil": 0x30})
    np.testing.assert_array_equal(f.stencil, 0x3F)
    # read mask: (ref & 0x0F) == (stencil & 0x0F): 0x15 & 0x0F = 5 = 0x35 & 0x0F
    f = frame(quad(color=GREEN, stencil={"test": True, "func": "equal", "ref": 0x15,
                                   "read_mask": 0x0F}), output={"clear_stencil": 0x35})
    np.testing.assert_array_equal(f.color[..., 1], 1.0)


# --------------------------------------------------------------------------------------
# Blending
# --------------------------------------------------------------------------------------

DST = (0.2, 0.4, 0.6, 0.8)  # the cleared framebuffer
SRC = (0.5, 0.25, 1.0, 0.5)  # the fragment


@pytest.mark.parametrize(("blend", "expected"), [
    ({"equation": "add", "src": "one", "dst": "one"}, (0.7, 0.65, 1.6, 1.3)),
    ({"equation": "subtract", "src": "one", "dst": "one"}, (0.3, -0.15, 0.4, -0.3)),
    ({"equation": "reverse_subtract", "src": "one", "dst": "one"}, (-0.3, 0.15, -0.4, 0.3)),
    ({"equation": "min", "src": "zero", "dst": "zero"}, (0.2, 0.25, 0.6, 0.5)),
    ({"equation": "max", "src": "zero", "dst": "zero"}, (0.5, 0.4, 1.0, 0.8)),
    # alpha blending over the background: 0.5·src + 0.5·dst
    ({"src": "src_alpha", "dst": "one_minus_src_alpha"}, (0.35, 0.325, 0.8, 0.65)),
    # src·dst (modulate)
    ({"src": "dst_color", "dst": "zero"}, (0.1, 0.1, 0.6, 0.4)),
    # src + dst·(1 − src) = (0.5 + 0.1, 0.25 + 0.3, 1 + 0, 0.5 + 0.4)
    ({"src": "one", "dst": "one_minus_src_color"}, (0.6, 0.55, 1.0, 0.9)),
    # 0.8·src + 0.2·dst
    ({"src": "dst_alpha", "dst": "one_minus_dst_alpha"}, (0.44, 0.28, 0.92, 0.56)),
    # constant (0.5, 0.5, 0.5, 0.25): RGB 0.5·src + 0.75·dst, alpha 0.25·0.5 + 0.75·0.8
    ({"src": "constant_color", "dst": "one_minus_constant_alpha",
      "constant": [0.5, 0.5, 0.5, 0.25]}, (0.4, 0.425, 0.95, 0.725)),
    # f = min(a_s, 1 − a_d) = min(0.5, 0.2) = 0.2 for RGB, 1 for alpha; plus dst
    ({"src": "src_alpha_saturate", "dst": "one"}, (0.3, 0.45, 0.8, 1.3)),
    # separate alpha: RGB as alpha blending, alpha = a_s·1 + a_d·0
    ({"src": "src_alpha", "dst": "one_minus_src_alpha", "src_alpha": "one",
      "dst_alpha": "zero"}, (0.35, 0.325, 0.8, 0.5)),
    # separate equations: RGB add (one, one), alpha reverse-subtract: 0.8 − 0.5
    ({"src": "one", "dst": "one", "equation_alpha": "reverse_subtract"},
     (0.7, 0.65, 1.6, 0.3)),
])
def test_blend_equations_and_factors(blend: dict[str, Any], expected: tuple[float, ...]) -> None:
    f = frame(quad(color=SRC, blend={"enabled": True, **blend}), size=4,
              output={"clear_color": list(DST)})
    np.testing.assert_allclose(f.color, np.broadcast_to(expected, (4, 4, 4)), atol=1e-6)


def srgb(v: float) -> float:
    """IEC 61966-2-1 encoding, written out here."""
    return 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055


@pytest.mark.parametrize("space", ["linear", "encoded"])
def test_blending_in_linear_vs_encoded_space(space: str) -> None:
    # background linear 0.2, fragment linear 0.8 with alpha 0.5, alpha blending, sRGB
    # output. Linear space: 0.5·0.8 + 0.5·0.2 = 0.5 in light, stored sRGB(0.5) = 0.735357.
    # Encoded space: 0.5·sRGB(0.8) + 0.5·sRGB(0.2). Alpha is never encoded: 0.5·0.5 + 0.5·1.
    f = frame(quad(color=(0.8, 0.8, 0.8, 0.5),
                   blend={"enabled": True, "src": "src_alpha", "dst": "one_minus_src_alpha",
                          "space": space}),
              size=4, output={"encoding": "srgb", "clear_color": [0.2, 0.2, 0.2, 1.0]})
    value = srgb(0.5) if space == "linear" else 0.5 * srgb(0.8) + 0.5 * srgb(0.2)
    if space == "linear":
        assert value == pytest.approx(0.735357, abs=1e-6)
    else:
        assert value == pytest.approx(0.5 * 0.906332 + 0.5 * 0.484529, abs=1e-6)
    np.testing.assert_allclose(f.color[..., :3], value, atol=1e-6)
    np.testing.assert_allclose(f.color[..., 3], 0.75, atol=1e-7)


@pytest.mark.parametrize(("encoding", "value", "code"), [
    # round(255·v): 0.123 → 31.365 → 31; 0.456 → 116.28 → 116; 0.789 → 201.195 → 201
    ("linear", 0.123, 31), ("linear", 0.456, 116), ("linear", 0.789, 201),
    ("linear", 1.0, 255), ("linear", 0.0, 0),
    # after encoding: sRGB(0.5) = 0.735357 → 187.52 → 188; sRGB(0.2) = 0.484529 → 123.56
    # → 124
    ("srgb", 0.5, 188), ("srgb", 0.2, 124),
])
def test_unorm8_stores_rounded_codes(encoding: str, value: float, code: int) -> None:
    f = frame(quad(color=(value, value, value, 1.0)), size=2,
              output={"format": "unorm8", "encoding": encoding})
    np.testing.assert_array_equal(f.color[..., :3], np.float32(code / 255))
    assert math.isclose(round(255 * (srgb(value) if encoding == "srgb" else value)), code)


def test_unorm8_alpha_blending_clamps_and_rounds() -> None:
    # dst 0.2 stored as round(51.0) = 51; src 1.0 at alpha 0.5 over it, linear encoding:
    # 0.5 + 0.5·51/255 = 0.6 → 255·0.6 = 153; adding twice more (one, one) saturates at 255
    blend = {"enabled": True, "src": "src_alpha", "dst": "one_minus_src_alpha"}
    out = {"format": "unorm8", "clear_color": [0.2, 0.2, 0.2, 1.0]}
    f = frame(quad(color=(1.0, 1.0, 1.0, 0.5), blend=blend), size=2, output=out)
    np.testing.assert_array_equal(f.color[..., 0], np.float32(153 / 255))
    add = {"enabled": True, "src": "one", "dst": "one"}
    f = frame(quad(color=(0.7, 0.7, 0.7, 1.0), copies=2, blend=add), size=2, output=out)
    np.testing.assert_array_equal(f.color[..., 0], np.float32(1.0))


def test_color_mask_per_channel() -> None:
    f = frame(quad(color=(0.5, 0.5, 0.5, 0.5), color_mask=[True, False, True, False]),
              size=2, output={"clear_color": [0.1, 0.2, 0.3, 0.4]})
    np.testing.assert_allclose(f.color, np.broadcast_to((0.5, 0.2, 0.5, 0.4), (2, 2, 4)),
                               atol=1e-7)


def test_primitive_order_within_a_draw() -> None:
    # two coincident triangles in one draw, no depth test: the later one wins everywhere
    tri = [(1, 1), (7, 1), (1, 7)]
    m = win_mesh(tri + tri, 8, 8, colors=[RED] * 3 + [GREEN] * 3)
    img = frame(m).color
    assert lit(img, 1) and not lit(img, 0)
