"""The adapters' shared floor without a GL context: the output stage (adapters/output.py)
against the reference's colour stage and hand-computed values, the course lighting's
uniform packer (adapters/gl.py), the one GLSL source the GL targets compile, and the
import rule (no adapter but ``reference`` imports ``reference_impl``)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
from casebuild import make_case, mesh

from renderconf.adapters import gl as glcore
from renderconf.adapters import output
from renderconf.adapters.pyrender_target import (
    PyrenderAdapter,
    PyrenderPBRAdapter,
    Variant,
)
from renderconf.model.case import Light
from renderconf.model.features import FEATURES
from renderconf.model.library import find_cases
from renderconf.model.scene import resolve
from renderconf.reference_impl import color, shade

ADAPTERS = Path(__file__).resolve().parents[1] / "adapters"
VALUES = np.concatenate([np.linspace(-1.5, 1.5, 30001), np.linspace(0.0, 0.004, 4001),
                         [0.0, -0.0, 0.0031308, -0.0031308, 1.0]])


@pytest.mark.parametrize("encoding", ["linear", "srgb", "gamma"])
def test_encode_is_the_reference_colour_stage_bit_for_bit(encoding: str) -> None:
    rgba = np.stack([VALUES, VALUES[::-1], -VALUES, np.full_like(VALUES, 0.25)], axis=-1)
    ours = output.encode(rgba, encoding, 2.2)
    theirs = color.encode(rgba, encoding, 2.2)
    assert np.array_equal(ours.view(np.uint64), np.asarray(theirs).view(np.uint64))
    assert np.array_equal(ours[..., 3], rgba[..., 3])  # alpha is never encoded


def test_srgb_hand_values() -> None:
    # the course's "RGB(0.5) vs. sRGB(0.73)"; the linear segment 12.92·v; odd extension
    assert output.srgb_encode(np.array(0.5)) == pytest.approx(0.735357, abs=1e-6)
    assert output.srgb_encode(np.array(0.001)) == pytest.approx(0.01292, rel=1e-12)
    assert output.srgb_encode(np.array(-0.5)) == pytest.approx(-0.735357, abs=1e-6)
    assert output.gamma_encode(np.array(0.25), 2.0) == pytest.approx(0.5, rel=1e-15)


def test_unknown_encoding_and_hdr_mode_are_named() -> None:
    with pytest.raises(ValueError, match="'rec709'"):
        output.encode([0.5, 0.5, 0.5, 1.0], "rec709")
    with pytest.raises(ValueError, match="'tonemap'"):
        output.apply_hdr(np.zeros((1, 4)), "tonemap")


@pytest.mark.parametrize("mode,divisor", [("clamp", 1.0), ("none", 1.0),
                                          ("max-normalize", 2.68), ("max-normalize", 0.0)])
def test_hdr_matches_the_reference(mode: str, divisor: float) -> None:
    rgba = np.stack([VALUES * 3.0, VALUES, VALUES + 1.0, np.full_like(VALUES, 1.5)], axis=-1)
    assert np.array_equal(output.apply_hdr(rgba, mode, divisor),
                          shade.apply_hdr(rgba, mode, divisor))


def test_quantisation_rounds_halves_up_and_clamps() -> None:
    v = np.array([-0.2, 0.0, 0.5 / 255, 0.49 / 255, 127.5 / 255, 1.0, 7.0, np.nan])
    assert output.unorm8(v).tolist() == [0, 0, 1, 0, 128, 255, 255, 0]
    assert np.array_equal(output.unorm8(VALUES), color.quantize_unorm8(VALUES))


def test_over_clear_composites_premultiplied_colour() -> None:
    surface = np.array([[0.2, 0.4, 0.6, 0.5], [0.0, 0.0, 0.0, 0.0]])
    covered = np.array([0.5, 0.0])
    got = output.over_clear(surface, covered, (0.1, 0.2, 0.3, 1.0))
    np.testing.assert_allclose(got, [[0.25, 0.5, 0.75, 1.0], [0.1, 0.2, 0.3, 1.0]])
    mask = output.over_clear(np.zeros((2, 3)), np.array([True, False]), (1.0, 1.0, 1.0))
    assert mask.tolist() == [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]


def test_finish_quantises_unorm8_and_reports_its_encoding() -> None:
    case = make_case(mesh([(0, 0, 0), (1, 0, 0), (0, 1, 0)]),
                     output={"format": "unorm8", "encoding": "srgb"})
    rgba = np.full((1, 1, 4), 0.5)
    got, encoding = output.finish(rgba, case.output)
    assert encoding == "srgb" and got.dtype == np.float32
    assert got[0, 0, 0] == np.float32(188 / 255)  # sRGB(0.5) = 0.7354 → code 188
    assert got[0, 0, 3] == np.float32(128 / 255)


def test_emulated_steps_are_feature_names() -> None:
    for step in output.STEP_FEATURES:
        assert output.emulated(step) <= set(FEATURES)
    assert PyrenderPBRAdapter.emulated == {"srgb-encoding", "gamma-encoding", "unorm8-output"}
    assert PyrenderAdapter.emulated == frozenset()  # the course shaders encode on the GPU


def test_light_uniforms_pad_to_the_interface() -> None:
    lights = [Light(type="directional", direction=[0.0, 0.0, -2.0]),
              Light(type="spot", position=[0.0, 1.0, 0.0], direction=[0.0, -1.0, 0.0],
                    spot_cutoff_deg=60.0)]
    u = glcore.light_uniforms(lights)
    assert u["u_light_count"] == 2
    assert all(len(v) == glcore.MAX_LIGHTS for k, v in u.items() if k != "u_light_count")
    assert u["u_light_type"][:3] == [0, 2, 0]
    assert u["u_light_dir"][0] == (-0.0, -0.0, 1.0)  # towards the light, unit
    assert u["u_spot_dir"][1] == (0.0, -1.0, 0.0)
    assert u["u_spot_cos_cutoff"][1] == pytest.approx(0.5, rel=1e-15)
    with pytest.raises(ValueError, match="9 lights"):
        glcore.light_uniforms(lights * 4 + lights[:1])


def test_lighting_uniforms_carry_the_scenes_hdr_divisor() -> None:
    # two lights of diffuse (1, 0.6, 0.2) on a white material: the divisor is 2 (the case)
    scene = resolve(find_cases(["shade.hdr.max_normalize"])[0])
    u = glcore.lighting_uniforms(scene, scene.draws[0])
    assert u["u_hdr_mode"] == glcore.HDR["max-normalize"]
    assert u["u_hdr_max"] == scene.hdr_max == 2.0
    assert u["u_light_count"] == 2


def test_both_shader_sets_compile_the_one_lighting_source() -> None:
    lighting = glcore.glsl_source("lighting.glsl")
    for stage in ("vertex", "fragment"):
        source = Variant("phong", True, "smooth", False).source(stage)
        assert lighting in source and "#define MODEL 1" in source
    unlit = Variant("unlit", False, "flat", True).source("fragment")
    assert "#define MODEL" not in unlit and "#define COLOR_INTERP flat" in unlit
    assert "vec4 shade(" not in Path(ADAPTERS / "pyrender_target.py").read_text()


def test_no_adapter_but_reference_imports_the_reference() -> None:
    offenders = []
    for path in sorted(ADAPTERS.rglob("*.py")):
        if path.name == "reference.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path.name}: {n}" for n in names if "reference_impl" in n]
    gl_targets = {"gl.py", "output.py", "moderngl_target.py", "gl_fixed_function.py",
                  "pyrender_target.py"}
    assert [o for o in offenders if o.split(":")[0] in gl_targets] == []
