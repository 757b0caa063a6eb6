"""Target ``mitsuba-path``: Mitsuba's ``path`` integrator with ``spp`` samples per pixel and
a box filter — what a Mitsuba user sees (soft, antialiased edges; interreflection).

It is stochastic and declared so: its frame carries ``renders`` independent renders, and
the judge's per-pixel statistical test (``renderconf.judge.statistical``) compares their mean
with the reference's pixel integrals; its verdicts are informative
(docs/targets/mitsuba.md, "mitsuba-path").
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.bsdf import draw_bsdf_dict
from renderconf.adapters.mitsuba.camera import (
    CameraSpec,
    camera_spec,
    sensor_dict,
    world_case,
)
from renderconf.adapters.mitsuba.evaluator import ExactScene
from renderconf.adapters.mitsuba.geometry import (
    convex,
    faces_towards,
    make_mesh,
    resolve_draw,
)
from renderconf.adapters.mitsuba.lights import ambient_environment, emitter_dict, light_specs
from renderconf.adapters.mitsuba.output_stage import EMULATED, clamp_hdr, finish
from renderconf.adapters.mitsuba.refusals import check_case
from renderconf.adapters.mitsuba.support import SUPPORTED, UNSUPPORTED
from renderconf.adapters.mitsuba.target import MitsubaTarget
from renderconf.adapters.mitsuba.variant import loaded
from renderconf.adapters.output import over_clear
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision
from renderconf.model.scene import Scene, resolve

Array = np.ndarray


def _refuse(scene: Scene, lit: bool) -> None:
    """What the path integrator cannot show as GL draws it: a lit mesh without normals,
    culling (it sees both sides), several draws without the depth test (it shows the
    nearest surface, not the last drawn), a depth buffer cleared below 1 (it has none)."""
    if lit and any(d.normals is None for d in scene.draws):
        raise NotSupported("a lit mesh has no normals")
    if any(d.state.cull != "none" for d in scene.draws):
        raise NotSupported("back-face culling: the path integrator sees both sides")
    if len(scene.draws) > 1 and not scene.draws[0].state.depth.test:
        raise NotSupported("several draws without the depth test: the path integrator "
                           "shows the nearest surface, not the last drawn")
    clear_depth = scene.case.output.clear_depth
    if scene.draws[0].state.depth.test and clear_depth < 1.0:
        raise NotSupported(f"the depth buffer is cleared to {clear_depth:g}, so the depth "
                           "test hides what lies beyond: the path integrator has no depth "
                           "buffer and shows every surface up to the far plane")


def _draw_mesh(scene: Scene, cam: CameraSpec, k: int, lit: bool) -> Any:
    """Draw k as a mesh with its BSDF; an unlit surface is black and glows with its
    interpolated vertex colour (an ``area`` emitter of ``mesh_attribute`` radiance, its
    faces wound towards the camera)."""
    mi, _ = loaded()
    sub = resolve_draw(scene, k)
    props = mi.Properties()
    if lit:
        props["bsdf"] = mi.load_dict(draw_bsdf_dict(scene.shading, scene.draws[k]))
        faces = sub.faces
    else:
        props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {
            "type": "rgb", "value": [0.0, 0.0, 0.0]}})
        props["emitter"] = mi.load_dict({"type": "area", "radiance": {
            "type": "mesh_attribute", "name": "vertex_color"}})
        eye = scene.eye if cam.kind == "perspective" else None
        faces = faces_towards(sub, eye, scene.viewer_direction)
    return make_mesh(f"draw{k}", sub.positions, sub.normals if lit else None, faces,
                     sub.colors, props)


#: the smallest difference :func:`_refuse_self_shadowing` counts (the arithmetic floor of
#: the statistical test's allowance, renderconf/expectation/statistical.py)
SELF_SHADOW_FLOOR = 2.0**-16


def _refuse_self_shadowing(exact: ExactScene) -> None:
    """Refuse a case where a curved surface's tessellation shadows itself.

    Near the terminator of a tessellated sphere the interpolated normal still faces the
    light (nᵀl > 0) while the facet itself faces away, and the course's highlight is not
    gated by nᵀl at all: the course's model lights those points, but a shadow ray from a
    facet facing away from the light enters the surface and is blocked. The exact target
    leaves a convex surface out of its own shadow rays; the path integrator cannot. The
    test: the exact evaluation with a convex draw's self-shadowing (``self_shadowing``)
    against the one without, pixel by pixel. Rendering the one without also makes the exact
    target's refusals of sides, which hold for the path integrator too."""
    free = exact.render()[0][..., :3]
    if not any(convex(exact.scene, k) for k in range(len(exact.scene.draws))):
        return
    shadowed = exact.shadowing_itself().render()[0][..., :3]
    differ = np.abs(free - shadowed).max(axis=-1) > SELF_SHADOW_FLOOR
    if differ.any():
        raise NotSupported(
            f"the tessellated surface shadows itself at {int(differ.sum())} pixels near its "
            "terminator, where the smooth surface it stands for is lit (the course's model "
            "has no self-shadowing); the path integrator's shadow rays cannot leave out the "
            "surface they start on")


class MitsubaPath(MitsubaTarget):
    """Target ``mitsuba-path``: Mitsuba's path integrator, ``spp`` samples per pixel (in
    ``renders`` independent renders of ``spp/renders`` each, seeds apart), box filter;
    stochastic, judged statistically."""

    name = "mitsuba-path"
    capabilities = Capabilities(features=SUPPORTED - {"depth-readback"},
                                precision=Precision(None, None), output="float32",
                                stochastic=True,
                                judged_as="statistical", informative=True,
                                reasons={**UNSUPPORTED, "depth-readback":
                                         "the path integrator gives no depth buffer"},
                                emulated=EMULATED)

    def __init__(self, variant: str | None = None, spp: int = 256, renders: int = 16,
                 max_depth: int = 8, seed: int = 0) -> None:
        super().__init__(variant)
        self.renders = int(renders)
        if self.renders < 2 or int(spp) < self.renders:
            raise ValueError(f"mitsuba-path: renders must be at least 2 and spp at least "
                             f"renders (got spp={spp}, renders={renders})")
        self.spp = int(spp) // self.renders * self.renders
        self.max_depth, self.seed = int(max_depth), int(seed)

    def _scene_dict(self, scene: Scene, cam: CameraSpec, lit: bool) -> dict[str, Any]:
        """The path integrator (emitters hidden when lit), the sensor at spp/renders, every
        draw, and when lit the lights and the ambient environment."""
        desc: dict[str, Any] = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": self.max_depth,
                           "hide_emitters": lit},
            "sensor": sensor_dict(cam, scene.width, scene.height, self.spp // self.renders)}
        for k in range(len(scene.draws)):
            desc[f"draw{k}"] = _draw_mesh(scene, cam, k, lit)
        if lit:
            for i, spec in enumerate(light_specs(scene)):
                desc[f"light{i}"] = emitter_dict(spec)
            environment = ambient_environment(scene)
            if environment is not None:
                desc["environment"] = environment
        return desc

    def _renders(self, mi_scene: Any) -> Array:
        """renders×H×W×4: independent renders (seeds apart) of spp/renders samples each;
        their spread is the noise the judge's statistical test needs, their mean the
        image."""
        mi, _ = loaded()
        each = self.spp // self.renders
        return np.stack([np.array(mi.render(mi_scene, spp=each,
                                            seed=self.seed * self.renders + k),
                                  dtype=np.float64) for k in range(self.renders)])

    def render(self, case: Case) -> Frame:
        self._ensure()
        mi, _ = loaded()
        t0 = time.perf_counter()
        scene = resolve(world_case(case))
        cam = camera_spec(scene)
        check_case(scene, cam)
        lit = scene.shading.model != "unlit"
        _refuse(scene, lit)
        # the exact target's refusals of ties (made as it is built) and of sides (made as it
        # shades, lit scenes only) hold for the path integrator too
        exact = ExactScene(case)
        if lit:
            _refuse_self_shadowing(exact)
        batches = self._renders(mi.load_dict(self._scene_dict(scene, cam, lit)))
        clear = np.asarray(case.output.clear_color, dtype=np.float64)
        # the film's alpha is the covered fraction of each pixel: composite over the clear
        # colour (what the film shows of the background is black)
        samples = over_clear(batches[..., :3], np.clip(batches[..., 3:4], 0.0, 1.0),
                             clear).astype(np.float32)
        img = batches.mean(axis=0)
        cover = np.clip(img[..., 3:4], 0.0, 1.0)
        surface_alpha = float(np.mean([d.material.diffuse[3] if lit else 1.0
                                       for d in scene.draws]))
        rgba = np.concatenate([over_clear(clamp_hdr(case, img[..., :3]), cover, clear),
                               over_clear(cover * surface_alpha, cover, clear[3:])], axis=-1)
        color, encoding = finish(case.output, rgba)
        return Frame(color=color, encoding=encoding, samples=samples,
                     meta={"renderer": f"Mitsuba 3 path ({self.spp} spp in {self.renders} "
                                       f"independent renders)",
                           "variant": str(self._variant), "spp": self.spp,
                           "renders": self.renders, "seconds": time.perf_counter() - t0})
