"""The reference's shared and vectorised parts against their definitions: outcodes, the
Sutherland–Hodgman pass over all edges at once, the sums and extremes taken vertex by
vertex, the last fragment per pixel and the layers of the visibility stage, one fragment
stage per sample position, and coverage doubt examined only where a target can differ."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from renderconf.expectation import coverage
from renderconf.model.case import load_case, parse_case
from renderconf.model.precision import GL
from renderconf.reference_impl import clip, pipeline, raster, visibility
from renderconf.reference_impl.pipeline import Variant, render


def _random_clip(n: int, seed: int = 0) -> np.ndarray:
    """Clip-space positions, many of them exactly on a plane (w = ±x, ±y, ±z, or 0)."""
    rng = np.random.default_rng(seed)
    c = rng.integers(-3, 4, size=(n, 4)).astype(np.float64)
    return c


def test_outcodes_set_bit_i_exactly_where_the_vertex_is_outside_plane_i() -> None:
    # the planes written out from -w <= x, y, z <= w and w >= W_EPSILON, in PLANES' order
    c = _random_clip(500)
    x, y, z, w = c.T
    outside = [w < clip.W_EPSILON, x + w < 0, w - x < 0, y + w < 0, w - y < 0, z + w < 0,
               w - z < 0]
    codes = clip.outcodes(c)
    assert codes.dtype == np.uint8
    for i, out in enumerate(outside):
        assert np.array_equal((codes >> i) & 1 == 1, out), clip.PLANES[i][0]


def test_frustum_cull_drops_exactly_the_triangles_outside_one_plane() -> None:
    c = _random_clip(600, seed=1).reshape(200, 3, 4)
    x, y, z, w = np.moveaxis(c, -1, 0)
    same_plane = [x + w < 0, w - x < 0, y + w < 0, w - y < 0, z + w < 0, w - z < 0]
    culled = np.any([s.all(axis=1) for s in same_plane], axis=0)
    assert np.array_equal(clip.frustum_cull(c), ~culled)
    assert np.array_equal(clip.frustum_cull(c, clip.outcodes(c)), ~culled)


def _sutherland_hodgman(poly: list[np.ndarray], gen: list[bool], plane: np.ndarray,
                        offset: float) -> tuple[list[np.ndarray], list[bool]]:
    """The textbook pass, one polygon, one edge at a time."""
    out, out_gen = [], []
    for i, a in enumerate(poly):
        b = poly[(i + 1) % len(poly)]
        da, db = a[:4] @ plane - offset, b[:4] @ plane - offset
        if da >= 0:
            out.append(a)
            out_gen.append(gen[i])
        if (da >= 0) != (db >= 0):
            t = da / (da - db)
            out.append(a + t * (b - a))
            out_gen.append(True)
    return out, out_gen


def test_a_clipping_pass_over_all_edges_at_once_is_the_textbook_pass() -> None:
    # triangles clipped plane after plane, as clip_triangles does: convex polygons that
    # gain at most one vertex per plane
    rng = np.random.default_rng(2)
    t_count, m, a = 80, 3 + len(clip.PLANES), 6
    poly = np.zeros((t_count, m, a))
    poly[:, :3] = rng.normal(size=(t_count, 3, a)) * 1.5
    poly[:, :3, 3] = rng.normal(size=(t_count, 3)) + 1.0
    count = np.full(t_count, 3)
    gen = np.zeros((t_count, m), dtype=bool)
    for name, plane in clip.PLANES:
        off = clip.plane_offset(name)
        got, n, got_gen = clip._clip_polygons_against(poly, count, gen, plane, off)
        for k in range(t_count):
            want, want_gen = _sutherland_hodgman(list(poly[k, :count[k]]),
                                                 list(gen[k, :count[k]]), plane, off)
            assert n[k] == len(want)
            if want:
                assert np.array_equal(got[k, :n[k]], np.array(want))
                assert got_gen[k, :n[k]].tolist() == want_gen
        poly, count, gen = got[:, :m], n, got_gen[:, :m]
    assert (count > 3).any() and (count == 0).any()  # some were cut, some dropped


def test_a_pass_with_every_vertex_inside_gives_the_polygons_back() -> None:
    poly = np.zeros((2, 10, 4))
    poly[:, :3, 3] = 1.0  # w = 1, x = y = z = 0: inside every plane
    poly[:, 3:] = np.nan  # past count: never read
    count = np.array([3, 3])
    gen = np.zeros((2, 10), dtype=bool)
    out, n, out_gen = clip._clip_polygons_against(poly, count, gen, clip.PLANES[1][1], 0.0)
    assert np.array_equal(n, count)
    assert np.array_equal(out[:, :3], poly[:, :3]) and not out_gen.any()


def test_vertex_sum_adds_in_vertex_order() -> None:
    # (1 + 1e16) − 1e16 = 0 in float64 (1e16 + 1 rounds to 1e16); 1 + (1e16 − 1e16) = 1
    q = np.array([[1.0, 1e16, -1e16], [0.25, 0.5, 0.25]])
    assert raster.vertex_sum(q).tolist() == [0.0, 1.0]


def test_vertex_extremes_are_the_minimum_and_maximum_over_the_vertices() -> None:
    a = np.array([[[3, -1], [0, 5], [2, 2]], [[-7, 4], [-7, 9], [1, -2]]])
    lo, hi = raster.vertex_extremes(a)
    assert lo.tolist() == [[0, -1], [-7, -2]]
    assert hi.tolist() == [[3, 5], [1, 9]]


def test_last_fragments_are_each_pixels_last_index() -> None:
    rng = np.random.default_rng(3)
    scratch = np.full(64, -1, dtype=np.int64)
    for pixel in (rng.integers(0, 50, size=400), rng.integers(0, 64, size=30)):
        last: dict[int, int] = {}
        for i, p in enumerate(pixel.tolist()):
            last[p] = i
        assert visibility.last_fragments(pixel, scratch).tolist() == sorted(last.values())
        assert (scratch == -1).all()  # left as it was found, for the next chunk
    assert visibility.last_fragments(np.zeros(0, dtype=np.int64), scratch).tolist() == []


def test_layers_hold_each_pixels_kth_fragment_in_primitive_order() -> None:
    pixel = np.array([5, 2, 5, 5, 2, 9])
    assert [layer.tolist() for layer in visibility.layers(pixel)] == [[1, 0, 5], [4, 2], [3]]


def _triangle_case(width: int = 16) -> object:
    return parse_case({
        "case": {"id": "test.parts.triangle", "title": "A triangle", "stage": "rasterization",
                 "why": "Unit test of the reference's parts.", "checks": ["coverage"]},
        "output": {"width": width, "height": width},
        "camera": {"type": "clip"},
        "mesh": [{"positions": [[-0.75, -0.75, 0.0], [0.75, -0.5, 0.0], [0.0, 0.75, 0.0]],
                  "indices": [[0, 1, 2]], "colors": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                  "state": {"depth": {"test": True}}}],
    })


def test_variants_at_one_sample_position_share_one_fragment_stage(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # one pass of the fragment stage over the fragments at each distinct sample position:
    # the triangle's F fragments at the centre and at (0.25, 0), 2·F rows
    calls: list[int] = []
    stage = pipeline._fragment_stage

    def counted(*args: object, **kwargs: object) -> np.ndarray:
        calls.append(len(args[2]))  # type: ignore[arg-type]
        return stage(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(pipeline, "_fragment_stage", counted)
    brighter = Variant(color=lambda rgba: rgba + 0.25)
    variants = (Variant(), Variant(0.25, 0.0), Variant(depth_slack=0.1), brighter,
                Variant(0.25, 0.0, depth_slack=-0.1))
    r = render(_triangle_case(), GL, variants)  # type: ignore[arg-type]
    inside = r.written
    assert calls == [2 * int(inside.sum())]  # the centre and (0.25, 0), in one pass
    assert np.array_equal(r.color[3][inside], r.color[0][inside] + 0.25)
    assert np.array_equal(r.color[2], r.color[0]) and np.array_equal(r.color[4], r.color[1])


CASES = Path(__file__).resolve().parent.parent / "cases"


@pytest.mark.parametrize("name", ["spot_exponent_falloff", "two_sided_lambert_physical",
                                  "phong_highlight_perspective_local"])
def test_a_sample_position_shaded_in_one_pass_with_others_is_shaded_as_alone(
        name: str) -> None:
    # the fragment stage runs once over the fragments at every sample position (S×F rows):
    # each position's colours and depths are those of a render at that position alone (a
    # spot light's cut-off, a local viewer's highlight; two-sided lighting, where each row
    # keeps its own polygon's facing and material)
    case = load_case(CASES / "shading" / f"{name}.toml")
    offsets = [(0.0, 0.0), (0.2, 0.0), (-0.2, 0.0), (0.0, 0.2), (0.0, -0.2)]
    together = render(case, GL, tuple(Variant(dx, dy) for dx, dy in offsets))
    for i, (dx, dy) in enumerate(offsets):
        alone = render(case, GL, (Variant(dx, dy),))
        assert np.array_equal(alone.color[0], together.color[i]), (dx, dy)
        assert np.array_equal(alone.depth[0], together.depth[i]), (dx, dy)


def test_the_image_does_not_depend_on_the_chunk_size(monkeypatch: pytest.MonkeyPatch) -> None:
    case = _triangle_case(64)
    whole = render(case, GL).frame  # type: ignore[arg-type]
    monkeypatch.setattr(raster, "CHUNK_PIXELS", 7)
    pieces = render(case, GL).frame  # type: ignore[arg-type]
    assert np.array_equal(whole.color, pieces.color)
    assert np.array_equal(whole.depth, pieces.depth)


def test_doubt_looks_only_at_triangles_a_target_of_our_precision_can_differ_on(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # vertices on the subpixel grid, away from rounding midpoints, none made by the
    # clipper, the same tie rule: a GL target covers exactly what the reference covers
    examined: list[int] = []
    candidates = raster.candidate_pixels

    def recorded(lo, hi, bits, width, height, ids=None):  # type: ignore[no-untyped-def]
        examined.extend([] if ids is None else np.asarray(ids).tolist())
        return candidates(lo, hi, bits, width, height, ids)

    r = render(_triangle_case(), GL)  # type: ignore[arg-type]
    monkeypatch.setattr(coverage.raster, "candidate_pixels", recorded)
    classes = coverage.coverage_classes(r, GL, GL)
    assert examined == []
    assert not (classes == coverage.MAY).any()
