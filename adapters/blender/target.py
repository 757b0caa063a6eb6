"""Targets ``blender-cycles`` and ``blender-eevee``: the case as a Blender scene
(:mod:`.scene`), rendered by one long-lived worker in Blender's own environment
(:mod:`.process`), its float RGBA finished in Python (docs/targets/blender.md).

- ``blender-cycles``: Cycles on the CPU, ``spp`` samples per pixel in ``renders``
  independent renders (seeds apart), box filter of one pixel, direct light only; stochastic,
  judged statistically as ``mitsuba-path`` is (renderconf.judge.statistical), informative.
- ``blender-eevee``: EEVEE (through Mesa), a rasterizer: one sample at each pixel centre,
  deterministic, judged by each case's own policy; informative.

The output stage is the suite's (adapters/output.py): the film's premultiplied colour over
the clear colour (``c + (1 − α)·c_clear``, α the covered fraction), the case's HDR mode,
encoding and quantisation — declared as emulated.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from renderconf.adapters import output
from renderconf.adapters.blender.process import (
    RENDER_TIMEOUT_S,
    STARTUP_TIMEOUT_S,
    Worker,
    blender_env,
    blender_python,
)
from renderconf.adapters.blender.scene import camera, lights, meshes, refuse
from renderconf.adapters.mitsuba.camera import world_case
from renderconf.adapters.mitsuba.output_stage import clamp_hdr
from renderconf.adapters.mitsuba.support import UNSUPPORTED, rgb
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision
from renderconf.model.scene import Scene, resolve

Array = np.ndarray

#: What a case may need of the Blender targets (everything else is not supported).
SUPPORTED: frozenset[str] = frozenset({
    "float-output", "unorm8-output", "alpha-output", "srgb-encoding", "gamma-encoding",
    "depth-test", "clip-space-input", "explicit-matrices", "perspective-camera",
    "orthographic-camera", "per-fragment-lighting", "unlit", "lambert",
    "directional-light", "point-light", "multiple-lights", "color-material",
    "two-sided-lighting", "xyz-colors"})

#: Why each other feature is not supported (shown in not-supported verdicts).
REASONS: dict[str, str] = {
    **{f: why for f, why in UNSUPPORTED.items() if f not in SUPPORTED},
    "phong": "Blender has no BSDF of the course's un-normalised Phong lobe (its glossy "
             "BSDFs are microfacet models)",
    "blinn-phong": "Blender has no BSDF of the un-normalised Blinn-Phong lobe (its glossy "
                   "BSDFs are microfacet models)",
    "spot-light-mitsuba": "Blender's spot blends its edge with a smoothstep of its own "
                          "(spot_blend), not a linear falloff between beam width and cut-off",
    "spot-light-gl": "Blender's spot has no cos^exponent falloff",
    "cull-face": "Cycles renders both sides of every face (backface culling is a viewport "
                 "setting)",
    "front-face-cw": "Blender's face normals follow the counter-clockwise winding",
    "depth-readback": "the targets return colour only",
    "depth-range": "a Blender camera has no depth range",
    "hdr-max-normalize": UNSUPPORTED["hdr-max-normalize"],
}

#: Steps the suite carries out on Blender's film (adapters/output.py).
EMULATED = output.emulated("composite", "encode", "quantise")


def _warm_up_scene() -> dict[str, Any]:
    """A 4×4 scene with each kind of material the targets build (Emission of the vertex
    colour, Diffuse BSDF of a colour and of the vertex colour) under a sun and a point
    light, seen by an orthographic camera from z = 2."""
    quad = {"positions": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
            "faces": [[0, 1, 2], [0, 2, 3]], "normals": [[0, 0, 1]] * 4,
            "colors": [[0.5, 0.5, 0.5, 1.0]] * 4}
    materials = [{"kind": "emission", "color": None}, {"kind": "diffuse", "color": [0.5] * 3},
                 {"kind": "diffuse", "color": None}]
    view = np.eye(4)
    view[2, 3] = 2.0
    return {"width": 4, "height": 4,
            "camera": {"type": "ORTHO", "matrix_world": view.tolist(), "ortho_scale": 2.0,
                       "shift_x": 0.0, "shift_y": 0.0, "clip_start": 1.0, "clip_end": 3.0,
                       "pixel_aspect": [1.0, 1.0]},
            "lights": [{"type": "SUN", "matrix_world": np.eye(4).tolist(), "color": [1.0] * 3,
                        "energy": 1.0},
                       {"type": "POINT", "matrix_world": view.tolist(), "color": [1.0] * 3,
                        "energy": 1.0}],
            "meshes": [{**quad, "material": m} for m in materials], "world": None}


#: the scene EEVEE's first render (its shader compilation) is made with
WARM_UP = _warm_up_scene()


def _capabilities(**kw: Any) -> Capabilities:
    missing = set(FEATURES) - SUPPORTED - set(REASONS)
    assert not missing, f"features without a reason: {sorted(missing)}"
    return Capabilities(features=SUPPORTED, precision=Precision(None, None),
                        output="float32", reasons=dict(REASONS), informative=True,
                        emulated=EMULATED, **kw)


def describe(case: Case) -> tuple[Scene, dict[str, Any]]:
    """The case's resolved scene and the worker's scene description without the engine
    settings (clip-space cases un-projected first); NotSupported with the reason where
    Blender cannot express it."""
    scene = resolve(world_case(case))
    cam = camera(scene)
    refuse(scene, cam)
    lit = scene.shading.model != "unlit"
    ambient = rgb(scene.shading.scene_ambient)
    world = ambient.tolist() if lit and scene.shading.model == "lambert" \
        and np.any(ambient != 0) else None
    return scene, {"width": scene.width, "height": scene.height, "camera": cam.spec,
                   "lights": lights(scene) if lit else [], "meshes": meshes(scene, lit),
                   "world": world}


def composite(case: Case, stack: Array) -> tuple[Array, Array]:
    """K×H×W×4 premultiplied films over the clear colour: (the K renders' RGB, the H×W×4
    image of their mean with the case's HDR mode, alpha ``α + (1 − α)·α_clear``)."""
    clear = np.asarray(case.output.clear_color, dtype=np.float64)
    stack = np.asarray(stack, dtype=np.float64)
    cover = np.clip(stack[..., 3:4], 0.0, 1.0)
    samples = output.over_clear(stack[..., :3], cover, clear)
    mean = stack.mean(axis=0)
    mean_cover = np.clip(mean[..., 3:4], 0.0, 1.0)
    rgba = np.concatenate([output.over_clear(clamp_hdr(case, mean[..., :3]), mean_cover, clear),
                           output.over_clear(mean_cover, mean_cover, clear[3:])], axis=-1)
    return samples, rgba


class BlenderTarget:
    """What both Blender targets share: the worker, availability, versions, rendering a
    description with the engine's settings. ``timeout_s`` bounds each render (Blender's
    own limit, below the runner's per case: :data:`~.process.RENDER_TIMEOUT_S`); the
    worker's start keeps :data:`~.process.STARTUP_TIMEOUT_S`."""

    name = "blender"
    engine = "CYCLES"
    capabilities = _capabilities()

    def __init__(self, samples: int, renders: int, seed: int = 0,
                 timeout_s: float = RENDER_TIMEOUT_S) -> None:
        self.samples, self.renders, self.seed = int(samples), int(renders), int(seed)
        self.worker = Worker(timeout_s)
        self._info: dict[str, Any] | None = None

    def available(self) -> tuple[bool, str]:
        if not blender_python().exists():
            return False, (f"no Blender environment at {blender_env()}: `make setup` builds "
                           "it (bpy 5.0.1 and numpy < 2 for Python 3.11)")
        try:
            info = self._versions()
        except Exception as exc:
            return False, f"the Blender worker does not start: {exc}"
        return True, (f"Blender {info['blender']} (bpy, Python {info['python']}), "
                      f"{self._device(info)}")

    def _device(self, info: dict[str, Any]) -> str:
        """What the engine renders on."""
        return f"Cycles on {info['cycles_device']}"

    def _versions(self) -> dict[str, Any]:
        if self._info is None:
            self._info = self.worker.request({"op": "info"}, STARTUP_TIMEOUT_S)
        return self._info

    def info(self) -> dict[str, str]:
        info = self._versions()
        return {"renderer": f"Blender {info['blender']} {self.engine}",
                "blender": str(info["blender"]), "python": str(info["python"]),
                "numpy": str(info["numpy"]), "cycles_device": str(info["cycles_device"]),
                "environment": str(blender_env()),
                "samples": f"{self.samples} per render, {self.renders} renders"}

    def films(self, description: dict[str, Any], timeout_s: float | None = None
              ) -> tuple[Array, float]:
        """The worker's K×H×W×4 premultiplied linear films of a description, and the
        seconds Blender took; ``timeout_s`` at most (default the worker's)."""
        out = self.worker.folder / "films.npy"
        spec = {**description, "engine": self.engine, "samples": self.samples,
                "renders": self.renders, "seed": self.seed}
        answer = self.worker.request({"op": "render", "scene": spec, "out": str(out)},
                                     timeout_s)
        stack = np.load(out)
        out.unlink()
        return stack, float(answer["seconds"])

    def render(self, case: Case) -> Frame:
        t0 = time.perf_counter()
        _, description = describe(case)
        stack, blender_s = self.films(description)
        samples, rgba = composite(case, stack)
        color, encoding = output.finish(rgba, case.output)
        return Frame(color=color, encoding=encoding, samples=self._samples(samples),
                     meta={"renderer": f"Blender {self.engine}", "samples": self.samples,
                           "renders": self.renders, "blender_seconds": blender_s,
                           "seconds": time.perf_counter() - t0})

    def _samples(self, samples: Array) -> Array | None:
        """The independent renders the statistical test reads (stochastic targets)."""
        return samples.astype(np.float32) if self.capabilities.stochastic else None

    def close(self) -> None:
        self.worker.close()


class BlenderCycles(BlenderTarget):
    """Target ``blender-cycles``: ``spp`` samples per pixel in ``renders`` independent
    renders of ``spp/renders`` each; judged statistically."""

    name = "blender-cycles"
    engine = "CYCLES"
    capabilities = _capabilities(stochastic=True, judged_as="statistical")

    def __init__(self, spp: int = 128, renders: int = 8, seed: int = 0,
                 timeout_s: float = RENDER_TIMEOUT_S) -> None:
        if int(renders) < 2 or int(spp) < int(renders):
            raise ValueError(f"blender-cycles: renders must be at least 2 and spp at least "
                             f"renders (got spp={spp}, renders={renders})")
        super().__init__(int(spp) // int(renders), int(renders), seed, timeout_s)


class BlenderEevee(BlenderTarget):
    """Target ``blender-eevee``: EEVEE, one render of ``samples`` anti-aliasing samples.
    With one sample (the default) EEVEE samples each pixel at its centre, as GL does, and
    renders the same image twice: deterministic, it is judged by each case's own policy
    (its buffers are half floats, docs/targets/blender.md, "EEVEE"); its verdicts are
    informative."""

    name = "blender-eevee"
    engine = "BLENDER_EEVEE"
    capabilities = _capabilities()

    def __init__(self, samples: int = 1, seed: int = 0,
                 timeout_s: float = RENDER_TIMEOUT_S) -> None:
        super().__init__(samples, 1, seed, timeout_s)
        self._warm = False

    def available(self) -> tuple[bool, str]:
        """Available, and warmed up: EEVEE compiles its shaders on its first render (tens of
        seconds on llvmpipe), so the first render is made here, where a target may take
        minutes to start, rather than in the first case, which has a case's time."""
        ok, why = super().available()
        if ok and not self._warm:
            try:
                self.films(WARM_UP, STARTUP_TIMEOUT_S)
            except Exception as exc:
                return False, f"EEVEE does not render: {exc}"
            self._warm = True
        return ok, why

    def _device(self, info: dict[str, Any]) -> str:
        return "EEVEE on the system's OpenGL driver"
