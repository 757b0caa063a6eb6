"""The whole reference pipeline: determinism across processes, frame orientation, the
tolerance intervals, and every case of the library loading and rendering."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from casebuild import WHITE, make_case, mesh
from oracle import expected_of

from renderconf.model.case import load_case, parse_case
from renderconf.model.frame import MAY

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = sorted((ROOT / "cases").glob("*/*.toml"))


# --------------------------------------------------------------------------------------
# Determinism
# --------------------------------------------------------------------------------------

SPOT_SCENE: dict[str, Any] = {
    "case": {"id": "test.spot", "title": "spot", "stage": "shading", "why": "test",
             "checks": ["color"]},
    "output": {"width": 32, "height": 32},
    "camera": {"type": "perspective", "fovy_deg": 60.0, "near": 0.5, "far": 10.0,
               "eye": [0.0, 0.0, 3.0], "target": [0.0, 0.0, 0.0]},
    "mesh": [{"positions": [[-1.5, -1.5, 0], [1.5, -1.5, 0], [1.5, 1.5, 0], [-1.5, 1.5, 0]],
              "normals": [[0, 0, 1]] * 4, "indices": [[0, 1, 2], [0, 2, 3]],
              "material": "white"}],
    "materials": {"white": {"ambient": [0, 0, 0], "diffuse": [1, 1, 1],
                            "specular": [0, 0, 0]}},
    # a spot 2 above the plane, pointing down, cut off at 20°: a disc of radius
    # 2·tan 20° ≈ 0.728 on the plane
    "light": [{"type": "spot", "position": [0.0, 0.0, 2.0], "direction": [0.0, 0.0, -1.0],
               "spot_cutoff_deg": 20.0}],
    "shading": {"model": "phong", "frequency": "per-fragment",
                "scene_ambient": [0.0, 0.0, 0.0]},
}

_SCRIPT = """
import hashlib, json, sys
from renderconf.expectation import expected_frame
from renderconf.model.case import parse_case
from renderconf.model.precision import GL
f = expected_frame(parse_case(json.loads(sys.stdin.read())), GL, "strict")
print(hashlib.sha256(f.color.tobytes()).hexdigest(),
      hashlib.sha256(f.lo.tobytes() + f.hi.tobytes() + f.coverage.tobytes()).hexdigest())
"""


def test_bit_identical_across_processes() -> None:
    data = json.dumps(SPOT_SCENE)
    digests = []
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        out = subprocess.run([sys.executable, "-c", _SCRIPT], input=data, env=env,
                             capture_output=True, text=True, check=True, timeout=120)
        digests.append(out.stdout.split())
    assert digests[0] == digests[1]
    f = expected_of(parse_case(SPOT_SCENE))
    assert digests[0][0] == hashlib.sha256(f.color.tobytes()).hexdigest()
    assert np.any(f.color[..., 0] > 0.5)  # the scene is not black


# --------------------------------------------------------------------------------------
# Orientation
# --------------------------------------------------------------------------------------

def test_upper_half_of_clip_space_is_the_top_rows() -> None:
    # a triangle wholly in y_ndc > 0 (window y > H/2): row 0 of ``.color`` is the top
    c = make_case(mesh([[-0.5, 0.25, 0, 1], [0.5, 0.25, 0, 1], [0.0, 0.9, 0, 1]],
                       color=WHITE), width=8, height=8)
    f = expected_of(c)
    rows = np.nonzero(f.color[..., 0].any(axis=1))[0]
    assert len(rows) and rows.max() < 4
    assert f.coverage is not None and not f.coverage[4:].any()
    # and the right half of NDC is the right columns
    c = make_case(mesh([[0.25, -0.5, 0, 1], [0.9, 0.0, 0, 1], [0.25, 0.5, 0, 1]],
                       color=WHITE), width=8, height=8)
    cols = np.nonzero(expected_of(c).color[..., 0].any(axis=0))[0]
    assert len(cols) and cols.min() >= 4


# --------------------------------------------------------------------------------------
# Tolerance intervals
# --------------------------------------------------------------------------------------

def _contains(f: Any) -> None:
    m = f.value_mask
    assert np.all(f.lo[m] <= f.color[m]) and np.all(f.color[m] <= f.hi[m])
    assert np.all(f.depth_lo[m] <= f.depth[m]) and np.all(f.depth[m] <= f.depth_hi[m])


def _plane_radius(size: int) -> np.ndarray:
    """Distance from the spot's centre of the plane point seen at each pixel centre (row 0
    at the top): eye (0,0,3) looking −z with fovy 60°, so the ray through NDC (x, y) meets
    z = 0 at 3·tan 30°·(x, y)."""
    j, i = np.mgrid[0:size, 0:size]
    x = (2 * i + 1) / size - 1
    y = 1 - (2 * j + 1) / size
    t = np.tan(np.radians(30.0)) * 3.0
    return np.hypot(x * t, y * t)


def test_intervals_contain_the_image_and_widen_at_the_spot_cutoff() -> None:
    data = json.loads(json.dumps(SPOT_SCENE))
    data["tolerance"] = {"position_px": 0.5, "reason": "wide sample spread for the test"}
    f = expected_of(parse_case(data))
    _contains(f)
    width = (f.hi - f.lo)[..., 0]
    r = _plane_radius(32)
    cutoff = 2.0 * np.tan(np.radians(20.0))
    px = 3.0 * np.tan(np.radians(30.0)) * 2 / 32  # plane units per pixel
    near_cut = np.abs(r - cutoff) < 0.3 * px
    far_from_cut = np.abs(r - cutoff) > 1.5 * px
    assert near_cut.any()
    # across the cut-off the samples see lit (~0.8) and dark: a wide interval; elsewhere
    # only the smooth falloff of the cosine over half a pixel and the arithmetic widening
    assert width[near_cut].min() > 0.3
    assert width[far_from_cut].max() < 0.1
    # with the default (1/256 pixel) sample spread the same pixels are narrow again
    g = expected_of(parse_case(SPOT_SCENE))
    _contains(g)
    gw = (g.hi - g.lo)[..., 0]
    assert np.median(gw[near_cut]) < 0.05 < np.median(width[near_cut])


def _flat(tolerance: dict[str, Any] | None = None, value: float = 0.5, **output: Any) -> Any:
    c = make_case(mesh([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1]],
                       color=(value, value, value, 1.0), indices=[[0, 1, 2], [0, 2, 3]],
                       depth={"test": True, "func": "always"}),
                  width=4, height=4, tolerance=tolerance, output=output or None)
    return expected_of(c)


def test_intervals_strict_profile_closed_form() -> None:
    # a flat 0.5: lo = 0.5 − (2^-12 + 2^-12·0.5), hi = 0.5 + the same
    f = _flat()
    _contains(f)
    d = 2.0**-12 * 1.5
    np.testing.assert_allclose(f.lo[..., 0], 0.5 - d, rtol=1e-6)
    np.testing.assert_allclose(f.hi[..., 0], 0.5 + d, rtol=1e-6)
    # depth 0.5 ± 2^-16
    np.testing.assert_allclose(f.depth_hi - f.depth_lo, 2 * 2.0**-16, rtol=1e-4)
    # unorm8: 255·0.5 = 127.5 is a rounding midpoint, so arithmetic error reaches both
    # codes 127 and 128; 255·0.4 = 102.0 is far from one, so only code 102 is allowed
    # (each widened by 2^-20: k/255 read back as float32 may be a float32 step off)
    g = _flat(format="unorm8")
    slack = 2.0**-20
    np.testing.assert_allclose(g.lo[..., 0], 127 / 255 - slack, rtol=1e-7)
    np.testing.assert_allclose(g.hi[..., 0], 128 / 255 + slack, rtol=1e-7)
    h = _flat(format="unorm8", value=0.4)
    np.testing.assert_allclose(h.lo[..., 0], 102 / 255 - slack, rtol=1e-7)
    np.testing.assert_allclose(h.hi[..., 0], 102 / 255 + slack, rtol=1e-7)


def test_intervals_respect_tolerance_overrides() -> None:
    f = _flat({"color_abs": 0.01, "color_rel": 0.0, "depth_abs": 0.001,
               "reason": "test override"})
    np.testing.assert_allclose(f.hi[..., 0] - f.lo[..., 0], 0.02, rtol=1e-5)
    np.testing.assert_allclose(f.depth_hi - f.depth_lo, 0.002, atol=1e-7)
    g = _flat({"profile": "weak"})  # 2^-8 abs and rel: 0.5 ± 2^-8·1.5
    np.testing.assert_allclose(g.hi[..., 0] - g.lo[..., 0], 2 * 1.5 * 2.0**-8, rtol=1e-5)
    h = _flat({"profile": "weak", "color_rel": 0.0, "reason": "absolute only"})
    np.testing.assert_allclose(h.hi[..., 0] - h.lo[..., 0], 2 * 2.0**-8, rtol=1e-5)


def test_may_pixels_are_not_value_checked() -> None:
    f = expected_of(parse_case(SPOT_SCENE))
    assert f.coverage is not None and f.value_mask is not None
    np.testing.assert_array_equal(f.value_mask, f.coverage != MAY)


# --------------------------------------------------------------------------------------
# The library
# --------------------------------------------------------------------------------------

def test_library_is_found() -> None:
    assert LIBRARY, "no case files under cases/*/*.toml"


@pytest.mark.parametrize("path", LIBRARY, ids=[f"{p.parent.name}/{p.stem}" for p in LIBRARY])
def test_library_case_renders(path: Path) -> None:
    case = load_case(path)
    f = expected_of(case)
    h, w = case.output.height, case.output.width
    assert f.color.shape == (h, w, 4) and f.color.dtype == np.float32
    for a in (f.color, f.lo, f.hi, f.depth, f.depth_lo, f.depth_hi):
        assert a is not None and np.all(np.isfinite(a))
    assert f.coverage is not None and f.coverage.shape == (h, w)
    assert f.depth is not None and f.depth.shape == (h, w)
    assert f.stencil is not None and f.stencil.shape == (h, w)
    _contains(f)
