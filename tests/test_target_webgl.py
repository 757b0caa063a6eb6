"""The webgl target (WebGL 2 in headless Chromium, ANGLE on SwiftShader) against the
reference: every library case it supports passes (the strict tier at the declared 4-bit
subpixel step) but one, which warns within the weak tier, and two fails, each shown to be
SwiftShader's behaviour by a minimal experiment (docs/targets/webgl.md); the not-supported
cases are exactly WebGL 2's limits, with their reasons; students' GLSL ES shaders are
graded; broken ones are errors naming the file.
Skipped, with the reason, where Chromium or Playwright is missing."""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from doctor_probe import DoctorProbe, doctor_fixture
from gltargets import check_pass, library, library_fixtures, start

from renderconf import grading
from renderconf.adapters.webgl import WebGLAdapter
from renderconf.adapters.webgl.browser import EXTENSIONS, Browser
from renderconf.adapters.webgl.shaders import to_es
from renderconf.grade_cli import grade_command
from renderconf.model.case import Case
from renderconf.model.scene import resolve
from renderconf.running import runner

pytestmark = [pytest.mark.xdist_group("target-webgl")]

ROOT = Path(__file__).resolve().parents[1]
SHADERS = ROOT / "examples" / "shaders"
CASES = library()
IDS = [c.id for c in CASES]

#: warn, not pass: the strict tier's intervals take the declared 1/16-pixel position step
#: (SUBPIXEL_BITS = 4, test_attributes_follow_snapped_vertices), which holds every steep
#: gradient but for one pixel of the capsule's coverage and colour; within the weak tier
SNAPPED_WARN = frozenset({"transform.mesh_file.capsule_model_matrix"})
#: fail: SwiftShader's results beyond the weak tier (docs/targets/webgl.md, "Fails")
RENDERER_FAIL = frozenset({"clip.line.clipped_endpoints", "vis.mesh_file.torus_depth"})
#: not-supported: what WebGL 2 cannot express here, and the words of each reason
NOT_SUPPORTED = {"raster.wide_line.diagonal": "ALIASED_LINE_WIDTH_RANGE",
                 "raster.wide_line.width_3": "ALIASED_LINE_WIDTH_RANGE",
                 "raster.wide_line.width_5": "ALIASED_LINE_WIDTH_RANGE",
                 "transform.depth_range.reversed": "WebGL 1.0 §6.12"}


#: verdicts only: no finding is asserted (the warns and fails are explained in the docs, not
#: diagnosed), so the library run skips diagnosis, three quarters of its time here
target, references, results = library_fixtures("webgl", diagnose=False)


@pytest.mark.parametrize("case_id", IDS)
def test_library_case(results: dict[str, runner.Result], case_id: str) -> None:
    result = results[case_id]
    if case_id in NOT_SUPPORTED:
        assert result.verdict == "not-supported", result
        assert NOT_SUPPORTED[case_id] in result.reason
    elif case_id in SNAPPED_WARN:
        assert result.verdict == "warn", (result.verdict, result.reason)
    elif case_id in RENDERER_FAIL:
        assert result.verdict == "fail", (result.verdict, result.reason)
    else:
        check_pass(result)


def test_capabilities_declare_the_context(target: runner.TargetProcess) -> None:
    """Precision from the context (SUBPIXEL_BITS), the tie rule unknown (neither GL ES nor
    ANGLE fixes it), wide lines refused with the line-width range."""
    caps = target.capabilities
    assert caps is not None
    assert caps.precision.subpixel_bits == int(target.info["SUBPIXEL_BITS"])
    assert caps.precision.tie_rule is None and caps.output == "float32"
    assert "wide-lines" not in caps.features
    assert "ALIASED_LINE_WIDTH_RANGE" in caps.reasons["wide-lines"]
    for key in ("chromium", "playwright", "UNMASKED_RENDERER", "VERSION",
                "SHADING_LANGUAGE_VERSION"):
        assert target.info[key], key
    assert target.info["VERSION"].startswith("WebGL 2.0")


# --- the renderer's own behaviour, in a minimal WebGL program --------------------------------

SNAP_VS = """#version 300 es
#extension GL_NV_shader_noperspective_interpolation : require
layout(location = 0) in vec4 p;
noperspective out float wx;
void main() { gl_Position = p; wx = (p.x / p.w + 1.0) * 32.0; }"""
SNAP_FS = """#version 300 es
#extension GL_NV_shader_noperspective_interpolation : require
precision highp float;
noperspective in float wx;
out vec4 o;
void main() { o = vec4(wx - gl_FragCoord.x, 0.0, 0.0, 1.0); }"""
DRAW_JS = """(a) => {
  const gl = document.getElementById('canvas').getContext('webgl2');
  const t = gl.createTexture(); gl.bindTexture(gl.TEXTURE_2D, t);
  gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RGBA32F, a.size, a.size);
  const f = gl.createFramebuffer(); gl.bindFramebuffer(gl.FRAMEBUFFER, f);
  gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, t, 0);
  gl.viewport(0, 0, a.size, a.size);
  const p = gl.createProgram();
  for (const [k, s] of [[gl.VERTEX_SHADER, a.vs], [gl.FRAGMENT_SHADER, a.fs]]) {
    const sh = gl.createShader(k); gl.shaderSource(sh, s); gl.compileShader(sh);
    gl.attachShader(p, sh);
  }
  gl.linkProgram(p); gl.useProgram(p);
  const b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(a.pos), gl.STATIC_DRAW);
  gl.enableVertexAttribArray(0); gl.vertexAttribPointer(0, 4, gl.FLOAT, false, 0, 0);
  gl.disable(gl.BLEND); gl.disable(gl.DEPTH_TEST);
  gl.drawArrays(gl[a.mode], 0, a.pos.length / 4);
  const out = new Float32Array(a.size * a.size * 4);
  gl.readPixels(0, 0, a.size, a.size, gl.RGBA, gl.FLOAT, out);
  return Array.from(out);
}"""


@pytest.fixture(scope="module")
def page(target: runner.TargetProcess) -> Iterator[Browser]:
    session = Browser()
    session.call("init", list(EXTENSIONS))
    yield session
    session.close()


def _draw(page: Browser, vs: str, fs: str, mode: str, pos: list[float], size: int
          ) -> np.ndarray:
    """The red channel (rows bottom-up) of one draw of ``pos`` into a size² RGBA32F buffer."""
    raw = page._page.evaluate(DRAW_JS, {"vs": vs, "fs": fs, "mode": mode, "size": size,
                                        "pos": [float(x) for x in pos]})
    return np.asarray(raw, dtype=np.float64).reshape(size, size, 4)[..., 0]


@pytest.mark.parametrize("offset", [1 / 64, 1 / 40, 1 / 33])
def test_attributes_follow_snapped_vertices(page: Browser, offset: float) -> None:
    """A triangle covering the 64×64 buffer, its vertices moved ``offset`` pixel right of
    the 1/16-pixel grid, carrying its own window x screen-linearly: with barycentrics of
    the exact vertices the attribute is ``gl_FragCoord.x`` at every centre (a linear
    function is reproduced exactly); SwiftShader's differs by the snap, ``offset`` itself
    (each offset is under 1/32 pixel, so the vertices snap back onto the grid): the
    step the strict tier's intervals take from the declared SUBPIXEL_BITS."""
    d = 2 * offset / 64  # window pixels → NDC
    pos = [-1 + d, -1, 0, 1, 3 + d, -1, 0, 1, -1 + d, 3, 0, 1]
    err = _draw(page, SNAP_VS, SNAP_FS, "TRIANGLES", pos, 64)
    assert np.allclose(err, offset, atol=1e-5), (offset, err.min(), err.max())


def _window_vertices(case: Case) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The one mesh of ``case`` in window coordinates (x, y in pixels, z = (z_ndc + 1)/2,
    GL ES 3.0 §2.12.1) from float32 clip coordinates, as the browser receives them; its
    triangles, the frame's width and height."""
    scene = resolve(case)
    (draw,) = scene.draws
    mvp = scene.projection @ scene.view @ draw.model
    clip = (draw.positions @ mvp.T).astype(np.float32).astype(np.float64)
    assert (clip[:, 3] > 0).all()  # nothing to clip: the whole torus is in front of the eye
    ndc = clip[:, :3] / clip[:, 3:4]
    w, h = scene.width, scene.height
    win = np.stack([(ndc[:, 0] + 1) * w / 2, (ndc[:, 1] + 1) * h / 2, (ndc[:, 2] + 1) / 2], 1)
    return win, np.asarray(draw.indices), w, h


def _nearest_depth(win: np.ndarray, triangles: np.ndarray, w: int, h: int) -> np.ndarray:
    """The depth test LESS by hand: at each pixel centre (rows bottom-up) the least window
    z of the triangles that contain it strictly, z = b₀z₀ + b₁z₁ + b₂z₂ with b the centre's
    barycentrics from the edge functions; inf where none does (centres on an edge, whose
    owner the tie rule decides, are left to the other triangle or to inf)."""
    z = np.full((h, w), np.inf)
    for a, b, c in (win[t] for t in triangles):
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        lo = np.maximum(np.floor(np.minimum(np.minimum(a, b), c)[:2]), 0).astype(int)
        hi = np.ceil(np.maximum(np.maximum(a, b), c)[:2]).astype(int)
        if area == 0 or (hi <= lo).any():
            continue
        x, y = np.meshgrid(np.arange(lo[0], min(hi[0], w)) + 0.5,
                           np.arange(lo[1], min(hi[1], h)) + 0.5)
        b0 = ((b[0] - x) * (c[1] - y) - (b[1] - y) * (c[0] - x)) / area
        b1 = ((c[0] - x) * (a[1] - y) - (c[1] - y) * (a[0] - x)) / area
        b2 = 1 - b0 - b1
        depth = b0 * a[2] + b1 * b[2] + b2 * c[2]
        sub = z[lo[1]:lo[1] + x.shape[0], lo[0]:lo[0] + x.shape[1]]
        keep = (b0 > 0) & (b1 > 0) & (b2 > 0) & (depth < sub)
        sub[keep] = depth[keep]
    return z


def test_torus_depth_is_the_snapped_mesh(target: runner.TargetProcess) -> None:
    """vis.mesh_file.torus_depth's fail, pixel by pixel: the depth the webgl target reads
    back is the torus's with its window x, y rounded to 1/16 pixel (corners keep their
    depths; :func:`_nearest_depth` by hand), not the unsnapped torus's. At (181, 198) (row
    from the top), a silhouette pixel beyond the weak tier, the snapped mesh gives 0.68258
    and the exact one 0.68206 (docs/targets/webgl.md, "Fails")."""
    case = next(c for c in CASES if c.id == "vis.mesh_file.torus_depth")
    win, triangles, w, h = _window_vertices(case)
    snapped_win = win.copy()
    snapped_win[:, :2] = np.round(win[:, :2] * 16) / 16
    exact, snapped = _nearest_depth(win, triangles, w, h), _nearest_depth(snapped_win,
                                                                         triangles, w, h)
    outcome = target.render(case)
    assert outcome.status == "ok" and outcome.frame is not None, outcome.message
    got = np.asarray(outcome.frame.depth, dtype=np.float64)[::-1]  # rows bottom-up
    y = h - 1 - 198
    assert abs(got[y, 181] - snapped[y, 181]) < 1e-6, (got[y, 181], snapped[y, 181])
    assert abs(got[y, 181] - exact[y, 181]) > 4e-4, (got[y, 181], exact[y, 181])
    both = np.isfinite(exact) & np.isfinite(snapped) & (got < 1)
    near_snapped = np.mean(np.abs(got - snapped)[both] < 1e-6)
    near_exact = np.mean(np.abs(got - exact)[both] < 1e-6)
    assert near_snapped > 0.995 and near_exact < 0.5, (both.sum(), near_snapped, near_exact)


WHITE_VS = """#version 300 es
layout(location = 0) in vec4 p;
void main() { gl_Position = p; }"""
WHITE_FS = """#version 300 es
precision highp float;
out vec4 o;
void main() { o = vec4(1.0); }"""


DEPTH_JS = """(a) => {
  const gl = document.getElementById('canvas').getContext('webgl2');
  const prog = (vs, fs) => {
    const p = gl.createProgram();
    for (const [k, s] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const sh = gl.createShader(k); gl.shaderSource(sh, s); gl.compileShader(sh);
      gl.attachShader(p, sh);
    }
    gl.linkProgram(p); return p;
  };
  const tex = (fmt, w, h) => {
    const t = gl.createTexture(); gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texStorage2D(gl.TEXTURE_2D, 1, fmt, w, h);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST); return t;
  };
  const n = a.size, color = tex(gl.RGBA32F, n, n), depth = tex(gl.DEPTH_COMPONENT32F, n, n);
  const f = gl.createFramebuffer(); gl.bindFramebuffer(gl.FRAMEBUFFER, f);
  gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, color, 0);
  gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.TEXTURE_2D, depth, 0);
  gl.viewport(0, 0, n, n); gl.disable(gl.BLEND);
  gl.clearColor(0, 0, 0, 0); gl.clearDepth(1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.enable(gl.DEPTH_TEST); gl.depthFunc(gl.ALWAYS); gl.depthRange(0, 1);
  gl.useProgram(prog(a.vs, a.fs));
  const b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(a.pos), gl.STATIC_DRAW);
  gl.enableVertexAttribArray(0); gl.vertexAttribPointer(0, 4, gl.FLOAT, false, 0, 0);
  gl.drawArrays(gl.TRIANGLES, 0, 3);
  // the depth texture copied texel for texel into a float buffer (no readPixels of depth)
  const out = tex(gl.RGBA32F, n, n), g = gl.createFramebuffer();
  gl.bindFramebuffer(gl.FRAMEBUFFER, g);
  gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, out, 0);
  gl.disable(gl.DEPTH_TEST); gl.useProgram(prog(a.copy_vs, a.copy_fs));
  gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, depth);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 0, 1, 3, -1, 0, 1, -1, 3, 0, 1]),
                gl.STATIC_DRAW);
  gl.drawArrays(gl.TRIANGLES, 0, 3);
  const rgba = new Float32Array(n * n * 4);
  gl.readPixels(0, 0, n, n, gl.RGBA, gl.FLOAT, rgba);
  gl.bindFramebuffer(gl.FRAMEBUFFER, f);
  const cov = new Float32Array(n * n * 4);
  gl.readPixels(0, 0, n, n, gl.RGBA, gl.FLOAT, cov);
  return [Array.from(rgba), Array.from(cov)];
}"""
COPY_FS = """#version 300 es
precision highp float;
uniform highp sampler2D u_depth;
out vec4 o;
void main() { o = vec4(texelFetch(u_depth, ivec2(gl_FragCoord.xy), 0).r, 0.0, 0.0, 1.0); }"""
#: the depth gradient of the silhouette experiment, per window pixel in x
DEPTH_SLOPE = 1 / 256


@pytest.mark.parametrize("offset", [1 / 64, 1 / 40, 1 / 33])
def test_depth_follows_snapped_vertices(page: Browser, offset: float) -> None:
    """The depth SwiftShader writes is the snapped triangle's. A triangle with corners at
    window (4 + δ, 4), (60 + δ, 4), (4 + δ, 60) in a 64×64 buffer, δ = ``offset`` (under
    1/32 pixel, so the 1/16-pixel snap moves each corner by −δ in x and not in y), window
    depth z = x / 256 at each corner (NDC z = 2z − 1, w = 1, depth range [0, 1]). Window
    depth is linear in window x and y (GL ES 3.0 §3.6.1), so the unsnapped triangle writes
    z = x_c / 256 at a centre x_c; the snapped one, whose corners keep their depths, the
    plane through the moved corners: z = (x_c + δ) / 256, δ / 256 more (6·10⁻⁵ to
    1.2·10⁻⁴, a thousand float32 steps). Every covered centre, the silhouette along the
    hypotenuse x + y = 64 included, holds the snapped plane's depth: at a silhouette a
    depth gradient g per pixel is moved by g·δ, the torus case's fail (docs/targets/webgl.md)."""
    corners = [(4 + offset, 4.0), (60 + offset, 4.0), (4 + offset, 60.0)]
    pos = [v for x, y in corners
           for v in (x / 32 - 1, y / 32 - 1, 2 * x * DEPTH_SLOPE - 1, 1.0)]
    raw, cov = page._page.evaluate(DEPTH_JS, {"vs": WHITE_VS, "fs": WHITE_FS, "size": 64,
                                              "copy_vs": WHITE_VS, "copy_fs": COPY_FS,
                                              "pos": pos})
    depth = np.asarray(raw, dtype=np.float64).reshape(64, 64, 4)[..., 0]
    covered = np.asarray(cov, dtype=np.float64).reshape(64, 64, 4)[..., 0] > 0
    rows, cols = np.nonzero(covered)
    xc = cols + 0.5
    # coverage: the centres strictly inside, and at most the hypotenuse's ties beyond them
    inside = {(j, i) for j in range(4, 60) for i in range(4, 60) if i + j + 1 < 64}
    assert inside <= set(zip(rows.tolist(), cols.tolist(), strict=True))
    assert ((rows + cols + 1 <= 64) & (cols >= 4) & (rows >= 4)).all()
    silhouette = rows + cols + 1 >= 63
    assert silhouette.sum() >= 55
    snapped, exact = (xc + offset) * DEPTH_SLOPE, xc * DEPTH_SLOPE
    got = depth[rows, cols]
    assert np.abs(got - snapped).max() < 1e-6, (offset, np.abs(got - snapped).max())
    assert np.abs(got - exact).min() > offset * DEPTH_SLOPE / 2
    assert np.abs(got[silhouette] - snapped[silhouette]).max() < 1e-6



def test_a_line_through_the_near_plane_is_lost(page: Browser) -> None:
    """Line 2 of clip.line.clipped_endpoints, from (0.3125, −0.5, 0, 1) to
    (0.4375, 2, −3, −1): z = −w at t = 0.2 (z + w goes 1 → −4), so the part t ∈ [0, 0.2]
    is inside the view volume (x, y within ±w there). Clipped by hand at t = 0.2 it covers
    the eight pixels the case lists, (21, 8) … (24, 15); given as it is, with w < 0 at one
    end, SwiftShader under ANGLE draws none of them: the renderer's clipping, not the
    adapter's (the case's fail, docs/targets/webgl.md)."""
    a = np.array([0.3125, -0.5, 0.0, 1.0])
    b = np.array([0.4375, 2.0, -3.0, -1.0])
    c = a + 0.2 * (b - a)
    assert abs(c[2] + c[3]) < 1e-12
    listed = {(21, 8), (21, 9), (22, 10), (22, 11), (23, 12), (23, 13), (24, 14), (24, 15)}
    by_hand = _draw(page, WHITE_VS, WHITE_FS, "LINES", [*a, *c], 32)
    assert {(x, y) for y, x in zip(*np.nonzero(by_hand > 0), strict=True)} == listed
    as_given = _draw(page, WHITE_VS, WHITE_FS, "LINES", [*a, *b], 32)
    assert not any(as_given[y, x] > 0 for x, y in listed)


# --- students' GLSL ES shaders ---------------------------------------------------------------

def _es_pair(folder: Path, stem: str, source: Path = SHADERS) -> list[str]:
    """The GLSL 330 pair ``stem.*`` as GLSL ES 3.00 (its version line replaced) in
    ``folder``; the two paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("vert", "frag"):
        path = folder / f"{stem}.{ext}"
        path.write_text(to_es((source / f"{stem}.{ext}").read_text()))
        paths.append(str(path))
    return paths


def _phong_cases() -> list:
    return [c for c in CASES if c.shading.model == "phong" and c.shading.frequency ==
            "per-fragment" and not c.shading.two_sided and c.shading.normalize
            and c.id not in SNAPPED_WARN | RENDERER_FAIL]


def test_student_shaders(tmp_path: Path, target: runner.TargetProcess,
                         references: runner.ReferenceCache) -> None:
    """A correct GLSL ES pair passes the per-fragment Phong cases; an unlit case is
    not-supported (graded on lighting); the pair with the light direction negated fails."""
    good = _es_pair(tmp_path / "good", "phong_per_fragment")
    wrong = _es_pair(tmp_path / "wrong", "light_direction_negated", ROOT / "tests" / "shaders")
    cases = _phong_cases()
    assert cases
    for proc in start("webgl", {"shaders": good}):
        for case in cases:
            check_pass(runner.evaluate(case, proc, references))
        unlit = next(c for c in CASES if c.shading.model == "unlit")
        result = runner.evaluate(unlit, proc, references)
        assert result.verdict == "not-supported" and result.reason
    for proc in start("webgl", {"shaders": wrong}):
        assert runner.evaluate(cases[0], proc, references).verdict == "fail"


def test_broken_shader_is_an_error_naming_the_file(tmp_path: Path,
                                                   target: runner.TargetProcess,
                                                   references: runner.ReferenceCache) -> None:
    """A fragment shader that does not compile: the target is unavailable with the
    compiler's log and the file's name, and a case is an error saying so."""
    vert, _ = _es_pair(tmp_path, "phong_per_fragment")
    frag = tmp_path / "broken.frag"
    frag.write_text("#version 300 es\nprecision highp float;\nout vec4 frag_color;\n"
                    "void main() { frag_color = vec4(1.0) }\n")  # missing semicolon
    proc = runner.TargetProcess("webgl", timeout_s=120, options={"shaders": [vert, str(frag)]})
    try:
        assert not proc.ensure()
        assert "do not compile or link" in proc.why and str(frag) in proc.why
        assert "ERROR" in proc.why  # the compiler's log
        result = runner.evaluate(_phong_cases()[0], proc, references)
    finally:
        proc.close()
    assert result.verdict == "error" and "do not compile or link" in result.reason


def test_grading_a_webgl_submission(tmp_path: Path, target: runner.TargetProcess) -> None:
    """``webgl_shaders = [VERT, FRAG]`` in submission.toml is graded on the webgl target."""
    folder = tmp_path / "subs" / "alice"
    _es_pair(folder, "phong_per_fragment")
    (folder / "submission.toml").write_text(
        'webgl_shaders = ["phong_per_fragment.vert", "phong_per_fragment.frag"]\n')
    case = _phong_cases()[0]
    rubric = tmp_path / "rubric.toml"
    rubric.write_text('[rubric]\ntitle = "WebGL"\n[stages]\nshading = 1\n')
    out = tmp_path / "grades"
    res = CliRunner().invoke(grade_command, [str(tmp_path / "subs"), "--rubric", str(rubric),
                                             "--cases", case.id, "-o", str(out)])
    assert res.exit_code == 0, res.output + repr(res.exception)
    score = json.loads((out / "alice" / "score.json").read_text())
    assert [c["verdict"] for c in score["cases"]] == ["pass"], score
    assert score["score"] == score["max_score"] > 0


def test_webgl_submission_files_are_checked(tmp_path: Path) -> None:
    """Bad ``webgl_shaders`` entries are the submission's error, naming the key."""
    for text, expected in [
        ("webgl_shaders = 'x'", "webgl_shaders: expected"),
        ("webgl_shaders = ['a.vert', 'a.frag']", "webgl_shaders[0]: expected a file"),
        ("webgl_shaders = ['../x.vert', 'a.frag']", "inside the submission folder"),
        ("shaders = ['a.vert', 'a.frag']\nwebgl_shaders = ['a.vert', 'a.frag']",
         "(both are given)"),
    ]:
        folder = tmp_path / f"s{abs(hash(text))}"
        folder.mkdir()
        (folder / "submission.toml").write_text(text)
        sub = grading.load_submission(folder)
        assert expected in sub.error, (text, sub.error)
    folder = tmp_path / "good"
    _es_pair(folder, "phong_per_fragment")
    (folder / "submission.toml").write_text(
        'webgl_shaders = ["phong_per_fragment.vert", "phong_per_fragment.frag"]\n')
    good = grading.load_submission(folder)
    assert (good.kind, good.target, good.error) == ("shaders", "webgl", "")


def test_missing_chromium_is_unavailable_with_the_reason(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No browser at the configured path: unavailable, the reason naming the path and
    the fix; nothing is launched."""
    missing = tmp_path / "no-chromium"
    monkeypatch.setenv("RENDERCONF_CHROMIUM", str(missing))
    adapter = WebGLAdapter()
    ok, why = adapter.available()
    adapter.close()
    assert not ok and str(missing) in why and "apt-get install chromium" in why


def test_es_derivation_replaces_only_the_version_line() -> None:
    """``to_es``: the first line becomes the ES header, the rest is kept byte for byte; a
    source that is not GLSL 330 is refused with what was expected."""
    src = "#version 330 core\nout vec4 c;\nvoid main() { c = vec4(1.0); }\n"
    es = to_es(src, ["GL_NV_shader_noperspective_interpolation"])
    assert es.startswith("#version 300 es\n#extension GL_NV_shader_noperspective_"
                         "interpolation : require\nprecision highp float;")
    assert es.endswith(src.partition("\n")[2])
    with pytest.raises(ValueError, match="#version 330 core"):
        to_es("#version 450\nvoid main() {}\n")


doctor = doctor_fixture()


def test_doctor_lists_webgl(target: runner.TargetProcess, doctor: DoctorProbe) -> None:
    row = doctor.rows["webgl"]
    assert row["available"], row["why"]
    assert row["info"]["UNMASKED_RENDERER"] == target.info["UNMASKED_RENDERER"]


# --- robustness: a hung or crashed page, sizes beyond the context, oversized files -----------

#: a fragment shader that never finishes above window row 20 (2·10¹⁵ iterations a fragment):
#: the cases 4 or 16 rows high never reach it, the 64-row ones do
LOOP = """
  if (gl_FragCoord.y > 20.0) {
    float s = 0.0;
    for (int j = 0; j < 1000000; j++) {
      for (int i = 0; i < 2000000000; i++) { s += sin(float(i) * float(j)); }
    }
    frag_color = vec4(s);
    return;
  }
"""


def test_a_shader_that_never_ends_is_bounded(tmp_path: Path,
                                             references: runner.ReferenceCache) -> None:
    """A student's fragment shader that loops on the tall cases: the page call is bounded
    (Chromium killed after ``call_timeout_s``), the case is an error saying so, and the
    next case, one the loop never reaches, passes against the reference in a new browser."""
    vert, frag = _es_pair(tmp_path, "phong_per_fragment")
    source = Path(frag).read_text()
    head, sep, body = source.partition("void main(void) {")
    assert sep
    Path(frag).write_text(head + sep + LOOP + body)
    cases = {c.id: c for c in _phong_cases()}
    tall, short = cases["shade.phong.highlight_sphere"], cases["shade.hdr.clamp"]
    assert tall.output.height == 64 and short.output.height == 16
    for proc in start("webgl", {"shaders": [vert, frag], "call_timeout_s": 8.0}):
        hung = runner.evaluate(tall, proc, references)
        assert hung.verdict == "error" and "did not answer within 8 s" in hung.reason, hung
        check_pass(runner.evaluate(short, proc, references))


def apart(test: Callable[..., None]) -> Callable[..., None]:
    """Run ``test`` in a thread of its own: Playwright's sync API allows one instance per
    thread, and this module's ``page`` fixture holds the main thread's."""
    @functools.wraps(test)
    def run(*args: object, **kwargs: object) -> None:
        with ThreadPoolExecutor(1) as pool:
            pool.submit(test, *args, **kwargs).result(timeout=600)
    return run


def _small_case() -> Case:
    return next(c for c in CASES if c.id == "shade.hdr.clamp")


@apart
def test_a_crashed_page_is_an_error_and_the_next_case_renders() -> None:
    """The page crashed (Chromium's own chrome://crash: "Target crashed"): that case is a
    RenderError saying so, the programs of the dead page are forgotten, and the next case
    renders in a new browser, the same pixels as before the crash."""
    from playwright.sync_api import Error

    from renderconf.adapters import RenderError

    adapter = WebGLAdapter()
    try:
        before = adapter.render(_small_case())
        assert adapter._browser is not None and adapter._programs
        with pytest.raises(Error):
            adapter._browser._page.goto("chrome://crash", timeout=30_000)
        with pytest.raises(RenderError, match="page crashed"):
            adapter.render(_small_case())
        assert adapter._browser is None and not adapter._programs
        after = adapter.render(_small_case())
    finally:
        adapter.close()
    assert np.array_equal(before.color, after.color) and np.array_equal(before.depth,
                                                                        after.depth)


@apart
def test_points_beyond_the_size_range_are_refused(tmp_path: Path) -> None:
    """A point size above ALIASED_POINT_SIZE_RANGE's maximum is not-supported with the
    range (GL ES 3.0 §3.4 clamps it): a context whose range ends at 1.5 refuses the size-2
    points of raster.point.sizes and draws the size-1 ones. A student's vertex shader
    that names gl_PointSize only in comments does not write it: points are refused."""
    from renderconf.adapters import NotSupported

    case = next(c for c in CASES if c.id == "raster.point.sizes"
                and any(d.state.point_size == 2 for d in resolve(c).draws))
    adapter = WebGLAdapter()
    try:
        adapter._session()
        assert adapter._init["info"]["ALIASED_POINT_SIZE_RANGE"][1] >= 64
        adapter._init["info"]["ALIASED_POINT_SIZE_RANGE"] = [1, 1.5]
        with pytest.raises(NotSupported, match=r"point_size = 2: ALIASED_POINT_SIZE_RANGE"):
            adapter.render(case)
    finally:
        adapter.close()
    vert = tmp_path / "p.vert"
    vert.write_text("#version 300 es\n// gl_PointSize = 4.0;\n/* gl_PointSize\n*/\n"
                    "in vec4 in_position;\nvoid main() { gl_Position = in_position; }\n")
    student = WebGLAdapter(shaders=[vert, vert])
    student._init = {"info": {"ALIASED_POINT_SIZE_RANGE": [1, 1023]}}
    draw = next(d for d in resolve(case).draws if d.primitive == "points")
    with pytest.raises(NotSupported, match="does not write"):
        student._refuse_points(draw)


@apart
def test_an_oversized_shader_file_is_refused_naming_it(tmp_path: Path) -> None:
    """A student's shader file over 1 MiB: the target is unavailable, the reason naming
    the file and the bound; the file is read at most once and never past the bound."""
    vert, _ = _es_pair(tmp_path, "phong_per_fragment")
    big = tmp_path / "big.frag"
    big.write_text("// " + "x" * (1 << 20) + "\n")
    adapter = WebGLAdapter(shaders=[vert, big])
    try:
        ok, why = adapter.available()
    finally:
        adapter.close()
    assert not ok and str(big) in why and f"over {1 << 20} bytes" in why, why


def _drivers() -> set[int]:
    """The pids of this process's children running Playwright's driver (``run-driver``)."""
    me, found = os.getpid(), set()
    for entry in Path("/proc").iterdir():
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rpartition(")")[2].split()[1]) == me and b"run-driver" in cmd:
            found.add(int(entry.name))
    return found


class _FailingClose:
    """A browser context whose ``close`` closes it and then raises, as Playwright's does
    when the browser is already gone."""

    def __init__(self, context: object) -> None:
        self.context = context

    def close(self) -> None:
        self.context.close()  # type: ignore[attr-defined]
        raise RuntimeError("Target page, context or browser has been closed")


@apart
def test_close_stops_the_driver_when_the_context_fails() -> None:
    """Browser.close stops Playwright's node driver and removes the profile folder even
    when closing the context raises."""
    before = _drivers()
    session = Browser()
    ours = _drivers() - before
    assert ours
    session._context = _FailingClose(session._context)
    with pytest.raises(RuntimeError, match="has been closed"):
        session.close()
    gone = [pid for pid in ours if not Path(f"/proc/{pid}").exists()
            or (Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] == "Z")]
    assert sorted(gone) == sorted(ours)
    assert not Path(session._folder).exists()
