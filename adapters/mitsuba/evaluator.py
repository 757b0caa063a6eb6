"""The exact evaluator: one camera ray through each pixel centre (``sensor.sample_ray`` at
the centre's film position, no jitter, no reconstruction filter), ``scene.ray_intersect``,
then for each delta light ``emitter.sample_direction``, a shadow ray (``ray_test``) and
``bsdf.eval``; no noise (docs/targets/mitsuba.md, "Visibility").
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.arrays import floats, mask, to_numpy, vec3
from renderconf.adapters.mitsuba.bsdf import draw_bsdf_dict
from renderconf.adapters.mitsuba.camera import camera_spec, sensor_dict, world_case
from renderconf.adapters.mitsuba.geometry import (
    convex,
    geometry,
    make_mesh,
    resolve_draw,
    single_layer,
)
from renderconf.adapters.mitsuba.lights import ambient_environment, emitter_dict, light_specs
from renderconf.adapters.mitsuba.refusals import (
    check_case,
    check_sides,
    check_ties,
    gl_front_facing,
)
from renderconf.adapters.mitsuba.variant import is_scalar, loaded
from renderconf.model.case import Case
from renderconf.model.scene import resolve

Array = np.ndarray

#: Most surfaces peeled along one ray when the visible one is not the first hit.
MAX_LAYERS = 16


def bounded_ray(o: Any, d: Any, maxt: Any) -> Any:
    """The ray from ``o`` along ``d`` ending at ``maxt`` (the camera's far clip).
    ``mi.Ray3f(o, d, x)`` would read ``x`` as the ray's time and leave it unbounded, so the
    bound is set by the copy constructor ``Ray3f(ray, maxt)``."""
    mi, _ = loaded()
    return mi.Ray3f(mi.Ray3f(o, d), maxt)


def window_depth(z_ndc: Array, depth_range: tuple[float, float]) -> Array:
    """Window depth from NDC depth through the depth range [n, f] (glDepthRange; OpenGL 4.6
    §13.8.1): ``z_w = z_ndc·(f − n)/2 + (f + n)/2``, clamped to the range."""
    n, f = depth_range
    return np.clip(z_ndc * (f - n) / 2.0 + (f + n) / 2.0, min(n, f), max(n, f))


class ExactScene:
    """One case's Mitsuba scene for exact evaluation: every draw merged into one mesh (the
    face index says which draw was hit), lights, environment, a BSDF per draw."""

    def __init__(self, case: Case) -> None:
        mi, _ = loaded()
        #: whether a convex draw's shadow rays test the draw itself too (the path
        #: integrator's shadows; :meth:`_occluders`, :meth:`shadowing_itself`)
        self.self_shadowing = False
        scene = resolve(world_case(case))
        self.case, self.scene = case, scene
        self.cam = camera_spec(scene)
        check_case(scene, self.cam)
        self.geo = geometry(scene)
        check_ties(scene, self.geo)
        self.model = scene.shading.model
        self.lit = self.model != "unlit"
        self.depth_test = scene.draws[0].state.depth.test
        self.lights = light_specs(scene) if self.lit else []
        if self.lit:
            missing = [d.index for d in scene.draws if d.normals is None]
            if missing:
                raise NotSupported(f"mesh {missing[0]} has no normals")
        g = self.geo
        self.mesh = make_mesh("all", g.positions, g.normals if self.lit else None, g.faces,
                              g.colors)
        self.mi_scene = mi.load_dict(self._scene_dict())
        self.occluders = self._occluders() if self.lit else []
        self.sensor = self.mi_scene.sensors()[0]
        self.emitters = [e for e in self.mi_scene.emitters() if not e.is_environment()]
        self.environment = self.mi_scene.environment()
        self.bsdfs = [mi.load_dict(draw_bsdf_dict(scene.shading, d))
                      for d in scene.draws] if self.lit else []
        self.front = gl_front_facing(scene, self.geo)
        self.alpha = np.array([d.material.diffuse[3] for d in scene.draws])

    def _scene_dict(self) -> dict[str, Any]:
        """The merged mesh, the lights and (``lambert`` scene ambient) the environment."""
        scene = self.scene
        desc: dict[str, Any] = {"type": "scene",
                                "sensor": sensor_dict(self.cam, scene.width, scene.height),
                                "mesh": self.mesh}
        for i, spec in enumerate(self.lights):
            desc[f"light{i}"] = emitter_dict(spec)
        environment = ambient_environment(scene)
        if environment is not None:
            desc["environment"] = environment
        return desc

    def shadowing_itself(self) -> ExactScene:
        """This scene with every draw among its own shadow rays' occluders, convex or not
        (the path integrator's shadows); the rest is shared, not rebuilt."""
        other = copy.copy(self)
        other.self_shadowing = True
        other.occluders = other._occluders() if self.lit else []
        return other

    def _occluders(self) -> list[Any]:
        """Per draw k, the scene its shadow rays test: the other draws, and draw k itself
        unless it is convex and :attr:`self_shadowing` is off (None: nothing can shadow
        it)."""
        mi, _ = loaded()
        scene, result = self.scene, []
        for k in range(len(scene.draws)):
            others = [j for j in range(len(scene.draws))
                      if j != k or self.self_shadowing or not convex(scene, j)]
            if not others:
                result.append(None)
                continue
            occ: dict[str, Any] = {"type": "scene"}
            for j in others:
                sub = resolve_draw(scene, j)
                occ[f"draw{j}"] = make_mesh(f"occluder{j}", sub.positions, None, sub.faces,
                                            None)
            result.append(mi.load_dict(occ))
        return result

    # -- rays -------------------------------------------------------------------------
    def camera_rays(self) -> tuple[Array, Array, Array]:
        """Origins, directions and lengths of the rays through every pixel centre, row 0 at
        the top: film position ((i + ½)/W, (j + ½)/H)."""
        mi, _ = loaded()
        W, H = self.scene.width, self.scene.height
        j, i = np.mgrid[0:H, 0:W]
        u = ((i + 0.5) / W).ravel()
        v = ((j + 0.5) / H).ravel()
        if is_scalar():
            rays = [self.sensor.sample_ray(0.0, 0.5, mi.Point2f(float(a), float(b)),
                                           mi.Point2f(0.5, 0.5))[0]
                    for a, b in zip(u, v, strict=True)]
            return (np.array([list(r.o) for r in rays]), np.array([list(r.d) for r in rays]),
                    np.array([float(r.maxt) for r in rays]))
        ray, _ = self.sensor.sample_ray(0.0, 0.5, mi.Point2f(floats(u), floats(v)),
                                        mi.Point2f(0.5, 0.5))
        n = W * H
        return to_numpy(ray.o, n, 3), to_numpy(ray.d, n, 3), to_numpy(ray.maxt, n)

    def _intersect(self, o: Array, d: Array, t: Array) -> tuple[Array, Array]:
        """(hit distance or inf, global face index or −1) per ray."""
        mi, _ = loaded()
        n = len(o)
        if is_scalar():
            dist, prim = np.full(n, np.inf), np.full(n, -1, np.int64)
            for k in range(n):
                si = self.mi_scene.ray_intersect(bounded_ray(mi.Point3f(*o[k]),
                                                             mi.Vector3f(*d[k]), float(t[k])))
                if si.is_valid():
                    dist[k], prim[k] = si.t, si.prim_index
            return dist, prim
        ray = bounded_ray(vec3(o, mi.Point3f), vec3(d, mi.Vector3f), floats(t))
        si = self.mi_scene.ray_intersect(ray)
        valid = to_numpy(si.is_valid(), n).astype(bool)
        dist = np.where(valid, to_numpy(si.t, n), np.inf)
        prim = np.where(valid, to_numpy(si.prim_index, n).astype(np.int64), -1)
        return dist, prim

    def _accepted(self, prim: Array, d: Array) -> Array:
        """Hits that culling keeps: a face is front-facing when its winding normal points
        back along the ray (CCW in window space ⇔ towards the camera)."""
        hit = prim >= 0
        out = hit.copy()
        if not np.any(hit):
            return out
        fd = self.geo.face_draw[prim[hit]]
        facing = np.einsum("ij,ij->i", self.geo.face_normals[prim[hit]], d[hit]) < 0
        keep = np.ones(len(fd), bool)
        for k, draw in enumerate(self.scene.draws):
            st = draw.state
            if st.cull == "none":
                continue
            front = facing if st.front_face == "ccw" else ~facing
            sel = fd == k
            if st.cull == "back":
                keep[sel] = front[sel]
            elif st.cull == "front":
                keep[sel] = ~front[sel]
            else:
                keep[sel] = False
        out[hit] = keep
        return out

    def visible(self) -> tuple[Array, Array, Array, Array]:
        """Per pixel: the ray (o, d, maxt) whose first hit is the visible surface, and that
        face (−1: background). With the depth test the first hit culling keeps; without it
        the last drawn (highest face index) along the ray — the painter's order of GL."""
        o, d, t = self.camera_rays()
        n = len(o)
        best = np.full(n, -1, np.int64)
        bo, bt = o.copy(), t.copy()
        # the rays still travelling: their pixel indices, origins, directions, lengths
        todo, co, cd, ct = np.arange(n), o, d, t
        for _ in range(MAX_LAYERS):
            if len(todo) == 0:
                return bo, d, bt, best
            dist, prim = self._intersect(co, cd, ct)
            ok = self._accepted(prim, cd)
            take = ok & (prim > best[todo]) if not self.depth_test else ok
            idx = todo[take]
            best[idx] = prim[take]
            bo[idx], bt[idx] = co[take], ct[take]
            hit = prim >= 0
            if self.depth_test:
                hit &= ~ok
            p = co + cd * np.where(hit, dist, 0.0)[:, None]
            eps = 1e-4 * (1.0 + np.abs(p).max(axis=1))
            adv = np.where(hit, dist + eps, 0.0)
            co = co + cd * adv[:, None]
            ct = ct - adv
            going = hit & (ct > 0)
            todo, co, cd, ct = todo[going], co[going], cd[going], ct[going]
        if len(todo):
            raise NotSupported(f"more than {MAX_LAYERS} surfaces overlap along a ray")
        return bo, d, bt, best

    # -- shading ----------------------------------------------------------------------
    def _shade_batch(self, o: Array, d: Array, t: Array, face: Array | None = None
                     ) -> tuple[Array, Array, Array]:
        """Linear RGB, alpha and hit distance for rays whose first hit is ``face`` (None:
        whatever each ray hits first; the caller reads misses from the distance, inf)."""
        mi, dr = loaded()
        n = len(o)
        ray = bounded_ray(vec3(o, mi.Point3f), vec3(d, mi.Vector3f),
                          floats(t) if not is_scalar() else float(t[0]))
        si = self.mi_scene.ray_intersect(ray)
        valid = si.is_valid()
        dr.eval(si, valid)
        ok = to_numpy(valid, n) > 0
        dist = np.where(ok, to_numpy(si.t, n), np.inf)
        if face is None:
            face = np.where(ok, to_numpy(si.prim_index, n).astype(np.int64), -1)
        if not self.lit:
            rgb = to_numpy(self.mesh.eval_attribute("vertex_color", si), n, 3)
            alpha = to_numpy(self.mesh.eval_attribute_1("vertex_alpha", si), n)
            return rgb.reshape(n, 3), alpha.reshape(n), dist.reshape(n)
        draw = np.where(face >= 0, self.geo.face_draw[np.maximum(face, 0)], -1)
        direct, lit_above = self._direct(si, draw)
        total = direct + self._environment_light(si, ray, draw)
        rgb = to_numpy(total, n, 3)
        seen = face >= 0
        viewer_above = to_numpy(mi.Frame3f.cos_theta(si.wi), n) > 0
        check_sides(self.scene, self.front[face[seen]], viewer_above[seen],
                    to_numpy(lit_above, n)[seen] > 0)
        return rgb, self.alpha[np.maximum(draw, 0)].astype(np.float64), dist.reshape(n)

    def _direct(self, si: Any, draw: Array) -> tuple[Any, Any]:
        """Σ over the delta lights of bsdf.eval(l)·weight, each ray shaded by the BSDF of
        the draw it hit and shadowed by that draw's occluders; and whether some light
        reaches the side of the shading normal (unshadowed or not)."""
        mi, dr = loaded()
        ctx = mi.BSDFContext()
        total = mi.Color3f(0.0)
        above = mi.Bool(False)
        for emitter in self.emitters:
            ds, weight = emitter.sample_direction(si, mi.Point2f(0.5, 0.5))
            shadow = si.spawn_ray_to(ds.p)
            wo = si.to_local(ds.d)
            above = above | ((mi.Frame3f.cos_theta(wo) > 0)
                             & (weight[0] + weight[1] + weight[2] > 0))
            value = mi.Color3f(0.0)
            for k, bsdf in enumerate(self.bsdfs):
                if not np.any(draw == k):
                    continue
                active = mask(draw == k)
                occluders = self.occluders[k]
                if occluders is not None:
                    active = active & ~occluders.ray_test(shadow, active)
                value = dr.select(active, bsdf.eval(ctx, si, wo, active), value)
            total = total + value * weight
        return total, above

    def _environment_light(self, si: Any, ray: Any, draw: Array) -> Any:
        """The constant environment's light, reflectance·L_env: ∫ f·cos·L dω over the
        unoccluded hemisphere for a diffuse BSDF (0 without an environment)."""
        mi, dr = loaded()
        total = mi.Color3f(0.0)
        if self.environment is None:
            return total
        env = dr.zeros(mi.SurfaceInteraction3f)
        env.wi = -ray.d
        radiance = self.environment.eval(env)
        for k, bsdf in enumerate(self.bsdfs):
            if not np.any(draw == k):
                continue
            active = mask(draw == k)
            total = total + dr.select(active, bsdf.eval_diffuse_reflectance(si, active)
                                      * radiance, 0.0)
        return total

    def _shade_visible(self) -> tuple[Array, Array, Array, Array, Array, Array]:
        """(o, d of every pixel's ray, hit mask, RGB, alpha, distance of the hit ones)."""
        scene = self.scene
        fast = not is_scalar() and all(draw.state.cull == "none" for draw in scene.draws) \
            and (self.depth_test or single_layer(scene, self.geo))
        if fast:  # the first hit is the visible one: one pass, shaded at once
            o, d, t = self.camera_rays()
            rgb, alpha, dist = self._shade_batch(o, d, t)
            hit = np.isfinite(dist)
            return o, d, hit, rgb[hit], alpha[hit], dist[hit]
        o, d, t, face = self.visible()
        hit = face >= 0
        if not np.any(hit):
            return o, d, hit, np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        if is_scalar():
            parts = [self._shade_batch(o[k:k + 1], d[k:k + 1], t[k:k + 1], face[k:k + 1])
                     for k in np.flatnonzero(hit)]
            rgb, alpha, dist = (np.concatenate([p[i] for p in parts]) for i in range(3))
            return o, d, hit, rgb, alpha, dist
        return (o, d, hit, *self._shade_batch(o[hit], d[hit], t[hit], face[hit]))

    def render(self) -> tuple[Array, Array, Array]:
        """(H×W×4 linear RGBA before HDR, zero where nothing is hit; H×W window depth, the
        hit point through P·V; H×W hit mask)."""
        scene, out = self.scene, self.case.output
        W, H = scene.width, scene.height
        rgba = np.zeros((W * H, 4))
        depth = np.full(W * H, out.clear_depth)
        o, d, hit, rgb, alpha, dist = self._shade_visible()
        if np.any(hit):
            rgba[hit, :3] = rgb
            rgba[hit, 3] = alpha
            p = o[hit] + d[hit] * dist[:, None]
            clip = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ \
                (scene.projection @ scene.view).T
            depth[hit] = window_depth(clip[:, 2] / clip[:, 3], scene.draws[0].state.depth_range)
            if self.depth_test:
                # the depth buffer starts at clear_depth: 'less' keeps only what is nearer
                hit &= depth < out.clear_depth
                depth[~hit] = out.clear_depth
                rgba[~hit] = 0.0
        return rgba.reshape(H, W, 4), depth.reshape(H, W), hit.reshape(H, W)

