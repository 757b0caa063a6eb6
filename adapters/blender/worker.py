"""The Blender worker: run by the Python of ``.venv-blender`` (where ``bpy`` is installed),
it imports only ``bpy``, ``numpy`` and the standard library — never renderconf.

Protocol (docs/targets/blender.md, "The worker"): one request per line of JSON on stdin;
the answer, one line of JSON, goes to the file descriptor given as the first argument
(Blender prints its own log on stdout and stderr, which the adapter keeps for errors); the
second argument, the suite's process id, is the process the worker dies with.

- ``{"op": "info"}`` → ``{"ok": true, "blender": ..., "python": ..., "numpy": ...,
  "cycles_device": ...}``;
- ``{"op": "render", "scene": {...}, "out": PATH}`` → renders ``renders`` independent
  images (seeds apart), saves them as ``renders×H×W×4`` float32 premultiplied linear RGBA
  (row 0 at the top) in the ``.npy`` file PATH and answers ``{"ok": true, "seconds": s}``;
- a failure answers ``{"ok": false, "error": "..."}`` and the worker keeps serving.

The scene (built by renderconf/adapters/blender/scene.py): ``engine`` (``CYCLES`` or
``BLENDER_EEVEE``), ``width``, ``height``, ``samples`` (per render), ``renders``, ``seed``,
``camera`` (``matrix_world``, ``type``, ``lens``/``sensor_height``/``shift_x``/``shift_y``
or ``ortho_scale``, ``clip_start``, ``clip_end``, ``pixel_aspect``), ``lights`` (``type``
SUN or POINT, ``matrix_world``, ``color``, ``energy``), ``world`` (background RGB, radiance) and
``meshes`` (``positions``, ``faces``, ``normals`` or null, ``colors`` per vertex, and
``material``: ``{"kind": "diffuse", "color": RGB | null}`` — null: the vertex colours —
or ``{"kind": "emission"}``, the vertex colours as emitted radiance).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from typing import Any

import bpy
import numpy as np

COLOR_ATTRIBUTE = "vertex_color"


def reset() -> Any:
    """An empty scene: factory settings, every object and orphan removed."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def settings(scene: Any, spec: dict[str, Any]) -> None:
    """Render settings: the engine, the size, Standard view transform (no tone curve, no
    look, exposure 0, gamma 1), a transparent film (alpha = covered fraction); Cycles on
    the CPU with a box pixel filter of width 1 (each pixel the mean over its square),
    direct light only, no denoising, no adaptive sampling, no light threshold; EEVEE
    without shadows, ray tracing or fast GI (the course's model has none)."""
    r = scene.render
    r.engine = spec["engine"]
    r.resolution_x, r.resolution_y, r.resolution_percentage = spec["width"], spec["height"], 100
    r.film_transparent = True
    r.use_compositing = False
    r.use_sequencer = False
    vs = scene.view_settings
    vs.view_transform, vs.look, vs.exposure, vs.gamma = "Standard", "None", 0.0, 1.0
    scene.display_settings.display_device = "sRGB"
    if spec["engine"] == "CYCLES":
        c = scene.cycles
        c.device = "CPU"
        c.samples = spec["samples"]
        c.use_adaptive_sampling = False
        c.use_denoising = False
        c.pixel_filter_type = "BOX"
        r.filter_size = 1.0
        c.max_bounces = 0
        c.light_sampling_threshold = 0.0
        c.sample_clamp_direct = 0.0
        c.sample_clamp_indirect = 0.0
        c.caustics_reflective = c.caustics_refractive = False
    else:
        e = scene.eevee
        e.taa_render_samples = spec["samples"]
        e.use_shadows = False  # the course's local lighting casts no shadows
        e.use_raytracing = False
        e.use_fast_gi = False
        r.filter_size = 1.0


def add_camera(scene: Any, cam: dict[str, Any]) -> None:
    """The camera: its world matrix (Blender's camera looks down its −z, y up, as GL's
    eye space), perspective with lens and sensor height (vertical fit) and shift, or
    orthographic with its scale; clip planes along the view axis; the pixel aspect."""
    data = bpy.data.cameras.new("camera")
    data.sensor_fit = "VERTICAL"
    if cam["type"] == "ORTHO":
        data.type = "ORTHO"
        data.ortho_scale = cam["ortho_scale"]
    else:
        data.type = "PERSP"
        data.sensor_height = cam["sensor_height"]
        data.lens_unit = "MILLIMETERS"
        data.lens = cam["lens"]
    data.shift_x, data.shift_y = cam["shift_x"], cam["shift_y"]
    data.clip_start, data.clip_end = cam["clip_start"], cam["clip_end"]
    scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = cam["pixel_aspect"]
    obj = bpy.data.objects.new("camera", data)
    obj.matrix_world = np.asarray(cam["matrix_world"]).T.tolist()
    scene.collection.objects.link(obj)
    scene.camera = obj


def add_light(scene: Any, k: int, light: dict[str, Any]) -> None:
    """A sun (strength = irradiance, W/m²) of angle 0, or a point light (power, W) of
    radius 0 with no soft falloff and no cut-off distance: delta lights, as the case's."""
    data = bpy.data.lights.new(f"light{k}", light["type"])
    data.color = light["color"]
    data.energy = light["energy"]
    if light["type"] == "SUN":
        data.angle = 0.0
    else:
        data.shadow_soft_size = 0.0
        data.use_soft_falloff = False  # the inverse-square law all the way in
        data.use_custom_distance = False
    obj = bpy.data.objects.new(f"light{k}", data)
    obj.matrix_world = np.asarray(light["matrix_world"]).T.tolist()
    scene.collection.objects.link(obj)


def material(k: int, spec: dict[str, Any]) -> Any:
    """A node tree: Diffuse BSDF (roughness 0: Lambert) of a colour or of the vertex colour
    attribute, or Emission (strength 1) of the vertex colour."""
    mat = bpy.data.materials.new(f"material{k}")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    if spec["kind"] == "emission":
        shader = nodes.new("ShaderNodeEmission")
        shader.inputs["Strength"].default_value = 1.0
    else:
        shader = nodes.new("ShaderNodeBsdfDiffuse")
        shader.inputs["Roughness"].default_value = 0.0
    if spec.get("color") is None:
        attr = nodes.new("ShaderNodeAttribute")
        attr.attribute_name = COLOR_ATTRIBUTE
        links.new(attr.outputs["Color"], shader.inputs["Color"])
    else:
        shader.inputs["Color"].default_value = [*spec["color"], 1.0]
    links.new(shader.outputs[0], out.inputs["Surface"])
    return mat


def add_mesh(scene: Any, k: int, spec: dict[str, Any]) -> None:
    """A mesh in world coordinates (identity object matrix): its faces, custom normals per
    vertex (smooth shading), the vertex colours as a float colour attribute on the points
    (interpolated barycentrically on the surface)."""
    positions = np.asarray(spec["positions"], dtype=np.float64)
    faces = np.asarray(spec["faces"], dtype=np.int64)
    mesh = bpy.data.meshes.new(f"mesh{k}")
    mesh.from_pydata(positions.tolist(), [], faces.tolist())
    mesh.update()
    if mesh.polygons:
        mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    if spec.get("normals") is not None:
        mesh.normals_split_custom_set_from_vertices(spec["normals"])
    attr = mesh.color_attributes.new(COLOR_ATTRIBUTE, "FLOAT_COLOR", "POINT")
    colors = np.asarray(spec["colors"], dtype=np.float32).reshape(-1)
    attr.data.foreach_set("color", colors)
    mesh.materials.append(material(k, spec["material"]))
    obj = bpy.data.objects.new(f"mesh{k}", mesh)
    scene.collection.objects.link(obj)


def add_world(scene: Any, rgb: list[float] | None) -> None:
    """The world: a Background of the scene ambient's radiance, or black (no light)."""
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = [*(rgb or (0.0, 0.0, 0.0)), 1.0]
    bg.inputs["Strength"].default_value = 1.0
    scene.world = world


def render_once(scene: Any, seed: int, folder: str) -> np.ndarray:
    """One render saved as a float32 OpenEXR (scene-linear, premultiplied RGBA), read back
    through Blender's image loader: H×W×4, row 0 at the top."""
    if scene.render.engine == "CYCLES":
        scene.cycles.seed = seed
    path = os.path.join(folder, f"render{seed}.exr")
    fmt = scene.render.image_settings
    fmt.file_format, fmt.color_depth, fmt.color_mode = "OPEN_EXR", "32", "RGBA"
    fmt.exr_codec = "NONE"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(path)
    image.alpha_mode = "PREMUL"
    w, h = image.size
    pixels = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    os.remove(path)
    return pixels.reshape(h, w, 4)[::-1]


def render(spec: dict[str, Any], out: str) -> float:
    """Build the scene of ``spec``, render it ``renders`` times, save the stack at ``out``;
    the seconds it took."""
    t0 = time.perf_counter()
    scene = reset()
    settings(scene, spec)
    add_camera(scene, spec["camera"])
    for k, light in enumerate(spec["lights"]):
        add_light(scene, k, light)
    for k, mesh in enumerate(spec["meshes"]):
        add_mesh(scene, k, mesh)
    add_world(scene, spec.get("world"))
    with tempfile.TemporaryDirectory(prefix="renderconf-blender-") as folder:
        stack = np.stack([render_once(scene, spec["seed"] + i, folder)
                          for i in range(spec["renders"])])
    np.save(out, stack)
    return time.perf_counter() - t0


def info() -> dict[str, Any]:
    """Blender's version, the Python and numpy it runs, the Cycles device."""
    prefs = bpy.context.preferences.addons["cycles"].preferences
    device = prefs.compute_device_type
    return {"blender": bpy.app.version_string, "python": sys.version.split()[0],
            "numpy": np.__version__,
            "cycles_device": "CPU" if device in ("NONE", "") else f"CPU ({device} unused)"}


def serve(reply_fd: int) -> None:
    """Answer requests from stdin until it closes."""
    with os.fdopen(reply_fd, "w") as replies:
        for line in sys.stdin:
            try:
                request = json.loads(line)
                if request["op"] == "info":
                    answer: dict[str, Any] = {"ok": True, **info()}
                else:
                    answer = {"ok": True, "seconds": render(request["scene"], request["out"])}
            except Exception as exc:  # answered, and the worker serves the next request
                answer = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            replies.write(json.dumps(answer) + "\n")
            replies.flush()


def die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when the thread that started it ends
    (``prctl(PR_SET_PDEATHSIG, SIGKILL)``), so that a render in progress does not outlive
    a suite killed in the middle of it; a parent already gone (its pid no longer ours)
    ends the worker now. Elsewhere nothing is asked (stdin's end still stops the worker)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)


if __name__ == "__main__":
    if len(sys.argv) > 2:
        die_with_parent(int(sys.argv[2]))
    serve(int(sys.argv[1]))
