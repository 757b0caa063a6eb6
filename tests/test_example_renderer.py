"""The example renderer, examples/renderers/minirast.c, as a real external program.

The correct ``minirast`` must pass (strict policy) every library case its renderer.toml
claims — unlit cases of all stages (not those that need alpha blending or other blend
equations, or the stencil test), the course-Phong cases (directional, point and GL spot
lights, k_c/k_l/k_q, per vertex and per fragment, HDR clamp and max-normalize), and, as it
speaks job protocol 2 and returns its depth buffer, the cases that check depth, judged on
their depth too. Each
deliberately wrong variant must fail a case of the stage it breaks while the correct one
passes it, and a job the program refuses (exit status 77) must come back as
``not-supported`` with the reason the program printed.

The programs are built here (``make -C examples/renderers``) when they are missing or out
of date; the module is skipped only when there is no C compiler or no cJSON / libpng.
"""

from __future__ import annotations

import fcntl
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
from library_runs import library_results

from renderconf import adapters
from renderconf.adapters import NotSupported
from renderconf.model.capabilities import requirements
from renderconf.model.library import find_cases, load_library
from renderconf.model.scene import resolve, scene_to_job
from renderconf.running import renderers, runner
from renderconf.running.results import Result

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "renderers"
CONFIG = EXAMPLE / "renderer.toml"
#: variant → the compile-time switch that makes it wrong (examples/renderers/Makefile)
SWITCHES = {"minirast": None, "minirast-affine": "NO_PERSPECTIVE",
            "minirast-nogamma": "NO_GAMMA", "minirast-noclip": "NO_CLIP",
            "minirast-ties": "ALL_TIES_IN", "minirast-corners": "PIXEL_CORNERS",
            "minirast-yflip": "ROWS_BOTTOM_UP", "minirast-blinn": "BLINN_FOR_PHONG"}
#: variant → (the stage it breaks, cases of that stage it must fail)
BROKEN = {
    "minirast-affine": ("interpolation", ["interp.smooth.tilted_gradient",
                                          "interp.smooth.clip_space_w"]),
    "minirast-nogamma": ("color", ["color.srgb.half_grey", "color.gamma.power_2_2",
                                   "color.unorm8.srgb_encoded"]),
    "minirast-noclip": ("clipping", ["clip.near.floor_behind_camera"]),
    "minirast-ties": ("rasterization", ["raster.fill_rule.shared_diagonal",
                                        "raster.pixel_centre.vertices_on_centres"]),
    "minirast-corners": ("rasterization", ["raster.pixel_centre.vertices_on_centres",
                                           "raster.small.subpixel_triangles"]),
    "minirast-yflip": ("transform", ["transform.viewport.offset",
                                     "transform.orthographic.offcentre_box"]),
    "minirast-blinn": ("shading", ["shade.phong.highlight_sphere",
                                   "shade.phong.red_plastic_sphere"]),
}
#: Cases the correct renderer must cover at least (its claims may grow, never shrink
#: below these): the unlit rasterization and interpolation cases the protocol can express,
#: and the course's Phong.
MUST_COVER = [
    "raster.fill_rule.shared_diagonal", "raster.fill_rule.other_diagonal",
    "raster.fill_rule.fan", "raster.degenerate.zero_area", "raster.line.axis_aligned",
    "raster.line.diagonal_endpoints", "raster.pixel_centre.vertices_on_centres",
    "raster.point.sizes", "raster.small.subpixel_triangles", "raster.thin.slivers",
    "interp.smooth.clip_space_w", "interp.smooth.pixel_centre_sampling",
    "interp.smooth.tilted_gradient", "interp.noperspective.clip_space_w",
    "interp.noperspective.tilted_gradient", "interp.flat.provoking_last",
    "shade.phong.highlight_sphere", "shade.phong.red_plastic_sphere",
    "shade.phong.multiple_lights", "shade.phong.highlight_perspective_local",
    "shade.gouraud.per_vertex_misses_highlight", "shade.gouraud.per_fragment_finds_highlight",
    "shade.point.inverse_square", "shade.point.attenuation_klq",
    "shade.spot.gl_cutoff_exponent", "shade.hdr.clamp", "shade.hdr.max_normalize",
]


def _build_problem(log: str) -> str | None:
    """Why the build cannot work on this machine (a reason to skip), or None."""
    if "cjson/cJSON.h" in log or "lcjson" in log:
        return "cJSON is not installed (Debian: apt-get install libcjson-dev)"
    if "png.h" in log or "lpng" in log:
        return "libpng is not installed (Debian: apt-get install libpng-dev)"
    return None


def _compile_directly(build: Path) -> subprocess.CompletedProcess[str]:
    """The Makefile's commands, for a machine with a compiler but no make."""
    log = []
    for name, switch in SWITCHES.items():
        cmd = ["cc", "-O2", "-std=c11", "-Wall", "-Wextra", "-D_DEFAULT_SOURCE",
               *([f"-D{switch}"] if switch else []), "-o", str(build / name),
               str(EXAMPLE / "minirast.c"), "-lcjson", "-lpng", "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        log.append(done.stdout + done.stderr)
        if done.returncode:
            return subprocess.CompletedProcess(cmd, done.returncode, "", "".join(log))
    return subprocess.CompletedProcess([], 0, "", "".join(log))


@pytest.fixture(scope="session")
def programs() -> Path:
    """examples/renderers/build/, with every program up to date (built under a lock: the
    xdist workers share the folder)."""
    if shutil.which("cc") is None:
        pytest.skip("no C compiler (cc) here: the example renderer cannot be built")
    build = EXAMPLE / "build"
    build.mkdir(exist_ok=True)
    with (build / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if shutil.which("make"):
            done = subprocess.run(["make", "-C", str(EXAMPLE)], capture_output=True, text=True)
        else:
            done = _compile_directly(build)
    if done.returncode != 0:
        log = done.stdout + done.stderr
        reason = _build_problem(log)
        if reason:
            pytest.skip(reason)
        pytest.fail(f"building the example renderer failed:\n{log}")
    return build


@pytest.fixture(scope="module")
def config() -> dict[str, dict[str, Any]]:
    return renderers.load_config(CONFIG)


def _run(cases: list[Any], target: str, options: dict[str, Any], out: Path) -> list[Result]:
    """``target`` on ``cases``, judged and not diagnosed: these tests read verdicts, reasons
    and checks, and diagnosis of the variants is tested on the whole library
    (tests/test_diagnosis_validation.py), so no diagnosis worker is started here."""
    run = runner.run(cases, runner.RunOptions(targets=[target], out=out, diagnose=False,
                                              target_options={target: options}))
    assert len(run.results) == len(cases)
    return run.results


@pytest.fixture(scope="module")
def correct_results(programs: Path, config: dict[str, dict[str, Any]],
                    tmp_path_factory: pytest.TempPathFactory) -> dict[str, Result]:
    """The correct renderer on the whole library, by case id."""
    results = library_results(tmp_path_factory, "minirast", config["minirast"])
    assert len(results) == len(load_library())
    return results


# --- the renderer file -------------------------------------------------------------------

def test_renderer_file_lists_the_programs_with_one_set_of_claims(
        config: dict[str, dict[str, Any]]) -> None:
    assert sorted(config) == sorted(SWITCHES)
    claims = config["minirast"]["capabilities"]
    assert claims["subpixel_bits"] == 8 and claims["tie_rule"] == "left-bottom"
    assert "depth-readback" in claims["features"]  # job protocol 2 returns depth
    for name, options in config.items():
        assert options["protocol"] == 2, name
        assert options["command"] == f"build/{name} {{job}}"
        assert options["base_dir"] == str(EXAMPLE)
        assert options["capabilities"] == claims, name  # the variants claim the same
        assert options["float_format"] == "exr"  # alpha comes back


@pytest.mark.parametrize("switch", list(SWITCHES.values()))
def test_source_compiles_without_warnings(programs: Path, switch: str | None) -> None:
    done = subprocess.run(
        ["cc", "-std=c11", "-Wall", "-Wextra", "-Werror", "-D_DEFAULT_SOURCE", "-O2",
         *([f"-D{switch}"] if switch else []), "-fsyntax-only", str(EXAMPLE / "minirast.c")],
        capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


# --- the correct renderer ----------------------------------------------------------------

def test_correct_renderer_passes_every_case_it_claims(
        correct_results: dict[str, Result]) -> None:
    supported = {i: r for i, r in correct_results.items() if r.verdict != "not-supported"}
    bad = {i: f"{r.verdict}: {r.reason}" for i, r in supported.items() if r.verdict != "pass"}
    assert not bad
    missing = [i for i in MUST_COVER if i not in supported]
    assert not missing, f"no longer covered: {missing}"
    assert len(supported) >= 59


def test_correct_renderer_refuses_only_what_it_does_not_claim(
        correct_results: dict[str, Result], config: dict[str, dict[str, Any]]) -> None:
    claimed = set(config["minirast"]["capabilities"]["features"])
    cases = {c.id: c for c in load_library()}
    for case_id, result in correct_results.items():
        lacking = requirements(cases[case_id]) - claimed
        assert (result.verdict == "not-supported") == bool(lacking), case_id
        if lacking:
            assert all(f in result.reason for f in lacking), result.reason


def test_the_depth_cases_pass_with_depth_checked(
        correct_results: dict[str, Result]) -> None:
    """Every library case that checks depth and that minirast claims passes, judged on the
    depth buffer it wrote (the EXR's Z channel): an independent C implementation against
    the reference's depth intervals."""
    depth_cases = [c for c in load_library() if "depth" in c.case.checks]
    run = [correct_results[c.id] for c in depth_cases
           if correct_results[c.id].verdict != "not-supported"]
    assert len(run) >= 12
    for r in run:
        assert r.verdict == "pass", f"{r.case_id}: {r.reason}"
        assert any(c.name == "depth.outside" for c in r.checks), r.case_id
        assert "depth" in r.metrics["case"]["checked"], r.case_id


def test_depth_comes_back_beside_an_8_bit_image(programs: Path,
                                               config: dict[str, dict[str, Any]],
                                               tmp_path: Path) -> None:
    """A depth case made 8-bit: the colour is a PNG, so the depth comes as depth.pfm."""
    cases = [c.model_copy(update={"output": c.output.model_copy(update={"format": "unorm8"})})
             for c in find_cases(["vis.depth.func_greater", "transform.depth_range.custom"])]
    results = _run(cases, "minirast", config["minirast"], tmp_path)
    for r in results:
        assert r.verdict == "pass", f"{r.case_id}: {r.reason}"
        assert any(c.name == "depth.outside" for c in r.checks), r.case_id


def test_pfm_output_is_judged_the_same(programs: Path, config: dict[str, dict[str, Any]],
                                       tmp_path: Path) -> None:
    """With the protocol's default float format (PFM, no alpha) the same program passes
    the float cases whose alpha is 1 everywhere."""
    minirast = config["minirast"]
    claims = {**minirast["capabilities"], "features": [
        f for f in minirast["capabilities"]["features"] if f != "alpha-output"]}
    options = {**minirast, "float_format": "pfm", "capabilities": claims}
    ids = ["interp.smooth.tilted_gradient", "shade.phong.highlight_sphere",
           "color.srgb.linear_ramp", "clip.near.floor_behind_camera"]
    results = _run(find_cases(ids), "minirast", options, tmp_path)
    assert [(r.case_id, r.verdict) for r in results] == [(i, "pass") for i in ids], \
        [r.reason for r in results]


# --- the wrong variants ------------------------------------------------------------------

@pytest.mark.parametrize("variant", list(BROKEN))
def test_wrong_variant_fails_a_case_of_the_stage_it_breaks(
        variant: str, config: dict[str, dict[str, Any]], correct_results: dict[str, Result],
        tmp_path: Path) -> None:
    stage, ids = BROKEN[variant]
    cases = find_cases(ids)
    assert all(c.stage == stage for c in cases)
    results = _run(cases, variant, config[variant], tmp_path)
    for r in results:
        assert r.verdict == "fail", f"{variant} on {r.case_id}: {r.verdict} {r.reason}"
        assert r.reason
        assert correct_results[r.case_id].verdict == "pass", r.case_id


# --- not supported -----------------------------------------------------------------------

def test_exit_77_is_not_supported_with_the_programs_reason(
        programs: Path, config: dict[str, dict[str, Any]], tmp_path: Path) -> None:
    """Claiming everything (features None: all), the Blinn-Phong case reaches the program,
    which refuses it; the runner records the reason it printed."""
    claims = {**config["minirast"]["capabilities"], "features": None}
    options = {**config["minirast"], "capabilities": claims}
    (result,) = _run(find_cases(["shade.blinn_phong.highlight_sphere"]), "minirast",
                     options, tmp_path)
    assert result.verdict == "not-supported"
    assert result.reason == "only the unlit and phong shading models"


def test_exit_77_from_the_program_itself(programs: Path, config: dict[str, dict[str, Any]],
                                         tmp_path: Path) -> None:
    """The program run by hand on a job it cannot draw, and through the adapter."""
    (case,) = find_cases(["vis.stencil.mask"])
    (tmp_path / "job.json").write_text(json.dumps(scene_to_job(resolve(case))))
    done = subprocess.run([str(programs / "minirast"), "job.json"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode == 77
    assert done.stderr.strip() == "not-supported: the stencil test"
    assert not (tmp_path / "output.pfm").exists()
    adapter = adapters.create("minirast", {**config["minirast"], "capabilities": {
        **config["minirast"]["capabilities"], "features": None}})
    assert adapter.available()[0]
    with pytest.raises(NotSupported, match="the stencil test"):
        adapter.render(case)
