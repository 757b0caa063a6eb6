"""A case resolved into arrays: the fully determined scene every renderer draws.

:func:`resolve` expands generators, fills defaults (white vertex colours, the GL default
material), builds the camera matrices and merges each mesh's state; the reference pipeline,
every adapter and the job file of docs/design.md §6 all start from this one :class:`Scene`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.model import camera, encoding
from renderconf.model.case import (
    Case,
    ClipCamera,
    Grid,
    Light,
    Material,
    MatricesCamera,
    Mesh,
    MeshFile,
    OrthographicCamera,
    PerspectiveCamera,
    RandomTriangles,
    Shading,
    State,
    UVSphere,
)

Array = np.ndarray


@dataclass(frozen=True)
class Draw:
    """One draw call, resolved: object-space attributes as float64 arrays."""

    index: int
    primitive: str
    positions: Array  # N×4 homogeneous, object space
    colors: Array  # N×4 linear RGBA
    normals: Array | None  # N×3 object space
    indices: Array  # K×k int64, k = vertices per primitive
    model: Array  # 4×4
    material: Material
    state: State
    #: the material of back-facing polygons under two-sided lighting (``material`` when the
    #: mesh names none)
    back_material: Material | None = None
    #: what ``colors`` are in: ``linear-srgb``, or ``cie-xyz`` (RGB = CIE XYZ, alpha as is),
    #: converted by the renderer (docs/cases.md, ``color_space``)
    color_space: str = "linear-srgb"

    @property
    def back(self) -> Material:
        """The material lighting the back of this draw's polygons under two-sided lighting."""
        return self.material if self.back_material is None else self.back_material


@dataclass(frozen=True)
class Scene:
    case: Case
    width: int
    height: int
    projection: Array  # 4×4
    view: Array  # 4×4
    eye: Array  # camera position in world space
    draws: tuple[Draw, ...]
    lights: tuple[Light, ...]
    shading: Shading

    @property
    def viewer_direction(self) -> Array:
        """The infinite viewer's direction (towards the viewer, world space): the eye-space
        +z axis, ``V⁻¹·(0, 0, 1, 0)``."""
        d = np.linalg.inv(self.view)[:3, 2]
        return d / np.linalg.norm(d)

    @property
    def hdr_max(self) -> float:
        """The divisor of HDR ``max-normalize`` (the course's "aperture" correction): the
        largest value the scene's lighting can reach, :func:`reachable_max` over its draws
        — under two-sided lighting over their front and back materials — with the vertex
        colours in linear sRGB (:func:`linear_colors`). A property of the case, shared by
        the reference and every target."""
        two_sided = self.shading.two_sided
        return max(reachable_max(m, self.lights, self.shading, linear_colors(d))
                   for d in self.draws
                   for m in ((d.material, d.back) if two_sided else (d.material,)))


def linear_colors(draw: Draw) -> Array:
    """A draw's vertex colours in linear sRGB: as given, or for ``color_space = "cie-xyz"``
    ``RGB = M⁻¹·XYZ`` (:func:`renderconf.model.encoding.xyz_to_linear_srgb`), alpha as is."""
    if draw.color_space == "cie-xyz":
        return encoding.xyz_to_linear_srgb(draw.colors)
    return draw.colors


#: which material colours follow the vertex colour under each ``color_material`` mode
#: (glColorMaterial, GL 2.1 §2.14.3)
COLOR_MATERIAL_TRACKS: dict[str, tuple[str, ...]] = {
    "none": (),
    "ambient": ("ambient",),
    "diffuse": ("diffuse",),
    "specular": ("specular",),
    "emission": ("emission",),
    "ambient_and_diffuse": ("ambient", "diffuse"),
}


def reachable_max(material: Material, lights: Sequence[Light], shading: Shading,
                  colors: Array | None = None) -> float:
    """The largest value one draw can reach, for ``hdr = "max-normalize"`` (the course's
    "HDR correction": divide by the potentially maximal value, the camera's "aperture").

    It is the largest RGB channel of the model's equation with every cosine, every
    highlight, every spot factor and every attenuation set to 1:

    - ``phong``, ``blinn-phong``: ``a_cs·A + Σ_l (I_A·A + I_D·D + I_S·S)``;
    - ``gl-fixed-function``: ``E + a_cs·A + Σ_l (I_A·A + I_D·D + I_S·S)``;
    - ``lambert``: ``a_cs·D + D/π · Σ_l E_l``;
    - ``unlit``: the largest RGB channel of ``colors`` (1 without them).

    Under ``color_material`` the tracked material colours are, channel by channel, the
    largest of ``colors`` (an upper bound over the fragments), or the material's own when
    ``colors`` is not given.
    """
    def rgb(c: Any) -> Array:
        return np.asarray(c, dtype=np.float64)[..., :3]

    rows = None if colors is None else np.asarray(colors, dtype=np.float64)
    if rows is not None and rows.shape[-1] == 3:
        rows = np.concatenate([rows, np.ones((len(rows), 1))], axis=-1)
    if shading.model == "unlit":
        return 1.0 if rows is None else float(rows[:, :3].max())
    tracked = () if rows is None else COLOR_MATERIAL_TRACKS[shading.color_material]
    A, D, S, E = (rgb(rows.max(axis=0)) if rows is not None and name in tracked
                  else rgb(getattr(material, name))
                  for name in ("ambient", "diffuse", "specular", "emission"))
    a_cs = rgb(shading.scene_ambient)
    if shading.model == "lambert":
        return float(np.max(a_cs * D + D / np.pi * sum((rgb(li.diffuse) for li in lights),
                                                       np.zeros(3))))
    total = a_cs * A + sum((rgb(li.ambient) * A + rgb(li.diffuse) * D
                            + rgb(li.specular) * S for li in lights), np.zeros(3))
    if shading.model == "gl-fixed-function":
        total = total + E
    return float(np.max(total))


def camera_matrices(case: Case) -> tuple[Array, Array]:
    """(P, V) for the case's camera."""
    cam = case.camera
    w, h = case.output.width, case.output.height
    if isinstance(cam, ClipCamera):
        return np.identity(4), np.identity(4)
    if isinstance(cam, MatricesCamera):
        return np.array(cam.projection, dtype=np.float64), np.array(cam.view, dtype=np.float64)
    view = camera.look_at(np.array(cam.eye), np.array(cam.target), np.array(cam.up))
    if isinstance(cam, PerspectiveCamera):
        aspect = cam.aspect if cam.aspect is not None else w / h
        return camera.perspective(cam.fovy_deg, aspect, cam.near, cam.far), view
    assert isinstance(cam, OrthographicCamera)
    return camera.orthographic(cam.left, cam.right, cam.bottom, cam.top,
                                  cam.near, cam.far), view


def uv_sphere(gen: UVSphere) -> tuple[Array, Array, Array]:
    """Positions, outward normals and CCW (seen from outside) triangle indices.

    Vertex (r, s) sits at polar angle θ = π·r/rings and azimuth φ = 2π·s/segments:
    ``p = c + R·(sin θ cos φ, cos θ, −sin θ sin φ)``; the seam column is duplicated.
    """
    rings, segs = gen.rings, gen.segments
    theta = np.pi * np.arange(rings + 1) / rings
    phi = 2.0 * np.pi * np.arange(segs + 1) / segs
    t, p = np.meshgrid(theta, phi, indexing="ij")
    normals = np.stack([np.sin(t) * np.cos(p), np.cos(t), -np.sin(t) * np.sin(p)], axis=-1)
    normals = normals.reshape(-1, 3)
    positions = np.asarray(gen.center) + gen.radius * normals
    r, s = np.meshgrid(np.arange(rings), np.arange(segs), indexing="ij")
    a = (r * (segs + 1) + s).ravel()
    b = a + segs + 1  # next ring down
    tris = []
    top = r.ravel() > 0
    bottom = r.ravel() < rings - 1
    tris.append(np.stack([a, b, a + 1], axis=1)[top])
    tris.append(np.stack([a + 1, b, b + 1], axis=1)[bottom])
    return positions, normals, np.concatenate(tris).astype(np.int64)


def grid(gen: Grid) -> tuple[Array, Array, Array]:
    """A subdivided rectangle in z = 0, normal +z, two CCW triangles per cell."""
    sx, sy = gen.size
    xs = np.linspace(-sx / 2, sx / 2, gen.nx + 1)
    ys = np.linspace(-sy / 2, sy / 2, gen.ny + 1)
    x, y = np.meshgrid(xs, ys, indexing="xy")
    positions = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (len(positions), 1))
    j, i = np.meshgrid(np.arange(gen.ny), np.arange(gen.nx), indexing="ij")
    a = (j * (gen.nx + 1) + i).ravel()
    b, c, d = a + 1, a + gen.nx + 2, a + gen.nx + 1
    indices = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return positions, normals, indices.astype(np.int64)


def random_triangles(gen: RandomTriangles) -> tuple[Array, Array, Array]:
    """``count`` small CCW triangles in clip space with random colours (PCG64(seed))."""
    rng = np.random.Generator(np.random.PCG64(gen.seed))
    centres = rng.uniform(-1.0, 1.0, (gen.count, 3))
    shape = np.array([[-0.5, -0.4], [0.5, -0.5], [0.1, 0.5]]) * gen.size
    jitter = rng.uniform(-0.25, 0.25, (gen.count, 3, 2)) * gen.size
    xy = centres[:, None, :2] + shape[None] + jitter
    z = np.repeat(centres[:, None, 2:3], 3, axis=1)
    positions = np.concatenate([xy, z, np.ones((gen.count, 3, 1))], axis=2).reshape(-1, 4)
    colors = np.concatenate([rng.uniform(0, 1, (gen.count * 3, 3)),
                             np.ones((gen.count * 3, 1))], axis=1)
    return positions, colors, np.arange(gen.count * 3, dtype=np.int64).reshape(-1, 3)


def mesh_file(gen: MeshFile) -> tuple[Array, Array, Array]:
    """Positions, normals and triangle indices of a model file, as read when the case was
    loaded (renderconf/model/meshfile.py): the file's vertices in its order, its normals
    (or trimesh's angle-weighted vertex normals), its triangles with its winding."""
    data = gen.data
    return data.positions.copy(), data.normals.copy(), data.indices.copy()


def resolve_mesh(index: int, mesh: Mesh, case: Case) -> Draw:
    material = case.materials[mesh.material] if mesh.material else Material()
    normals: Array | None
    gen = mesh.generator
    if isinstance(gen, RandomTriangles):
        positions, colors, indices = random_triangles(gen)
        normals = None
    elif gen is not None:
        make = uv_sphere if isinstance(gen, UVSphere) else \
            mesh_file if isinstance(gen, MeshFile) else grid
        positions, normals, indices = make(gen)  # type: ignore[operator]
        rgba = tuple(gen.color) + ((1.0,) if len(gen.color) == 3 else ())
        colors = np.tile(np.asarray(rgba, dtype=np.float64), (len(positions), 1))
    else:
        assert mesh.positions is not None
        positions = np.array([list(p) + ([1.0] if len(p) == 3 else []) for p in mesh.positions],
                             dtype=np.float64)
        n = len(positions)
        colors = (np.array([list(c) + ([1.0] if len(c) == 3 else []) for c in mesh.colors],
                           dtype=np.float64)
                  if mesh.colors is not None else np.ones((n, 4)))
        normals = np.array(mesh.normals, dtype=np.float64) if mesh.normals is not None else None
        k = mesh.vertices_per_primitive
        indices = (np.array(mesh.indices, dtype=np.int64).reshape(-1, k)
                   if mesh.indices is not None else np.arange(n, dtype=np.int64).reshape(-1, k))
    return Draw(
        index=index,
        primitive=mesh.primitive,
        positions=camera.to_homogeneous(positions),
        colors=np.asarray(colors, dtype=np.float64),
        normals=None if normals is None else np.asarray(normals, dtype=np.float64),
        indices=indices,
        model=np.array(mesh.model, dtype=np.float64),
        material=material,
        state=mesh.state,
        back_material=case.materials[mesh.back_material] if mesh.back_material else None,
        color_space=mesh.color_space,
    )


def resolve(case: Case) -> Scene:
    """The case as arrays: camera matrices, eye, and one :class:`Draw` per mesh."""
    projection, view = camera_matrices(case)
    eye = np.linalg.inv(view)[:3, 3]
    return Scene(
        case=case,
        width=case.output.width,
        height=case.output.height,
        projection=projection,
        view=view,
        eye=eye,
        draws=tuple(resolve_mesh(i, m, case) for i, m in enumerate(case.mesh)),
        lights=tuple(case.light),
        shading=case.shading,
    )


def _listify(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


#: The version of the job format a job has unless asked otherwise (docs/external.md;
#: schema renderconf/schema/job-1.json).
JOB_VERSION = 1
#: Every version of the job format (schemas renderconf/schema/job-N.json): 2 adds
#: ``output.depth``, where the program may write its depth buffer.
JOB_VERSIONS = (1, 2)

#: The image file a program writes, by output format: float32 → PFM, unorm8 → PNG.
JOB_FILE_FORMATS = {"float32": "pfm", "unorm8": "png"}
#: The depth file of a version-2 job whose colour is not an EXR file: one-channel PFM.
JOB_DEPTH_FILE = "depth.pfm"


def job_depth_output(output_path: str, file_format: str) -> dict[str, str]:
    """Where a version-2 job's program writes its depth buffer (``output.depth``): the
    ``Z`` channel of the colour file when that is OpenEXR (``exr-z``), else a one-channel
    PFM of its own, :data:`JOB_DEPTH_FILE` (``pfm``)."""
    if file_format == "exr":
        return {"path": output_path, "file_format": "exr-z"}
    return {"path": JOB_DEPTH_FILE, "file_format": "pfm"}


def scene_to_job(scene: Scene, output_path: str | None = None,
                 file_format: str | None = None, version: int = JOB_VERSION
                 ) -> dict[str, Any]:
    """The fully resolved scene as plain JSON data (the job of docs/design.md §6): explicit
    matrices M, V, P (row-major) beside the camera parameters, every vertex attribute,
    materials, lights, state, and the output.

    ``version`` is one of :data:`JOB_VERSIONS`; ``output.path`` and ``output.file_format``
    say which file the program must write (by default ``output.pfm`` for float32,
    ``output.png`` for unorm8, relative to the program's working directory); version 2
    adds ``output.depth`` (:func:`job_depth_output`)."""
    if version not in JOB_VERSIONS:
        raise ValueError(f"unknown job version {version!r}; expected one of {JOB_VERSIONS}")
    case = scene.case
    file_format = file_format or JOB_FILE_FORMATS[case.output.format]
    path = output_path or f"output.{file_format}"
    output: dict[str, Any] = {**case.output.model_dump(mode="json"), "path": path,
                              "file_format": file_format}
    if version >= 2:
        output["depth"] = job_depth_output(path, file_format)
    return {
        "version": version,
        "case": case.case.model_dump(mode="json"),
        "output": output,
        "camera": {
            "parameters": case.camera.model_dump(mode="json"),
            "projection": _listify(scene.projection),
            "view": _listify(scene.view),
            "eye": _listify(scene.eye),
            "viewer_direction": _listify(scene.viewer_direction),
        },
        "shading": case.shading.model_dump(mode="json"),
        "lights": [light.model_dump(mode="json") for light in scene.lights],
        "draws": [
            {
                "primitive": d.primitive,
                "model": _listify(d.model),
                "positions": _listify(d.positions),
                "colors": _listify(d.colors),
                "normals": _listify(d.normals),
                "indices": _listify(d.indices),
                "material": d.material.model_dump(mode="json"),
                "back_material": d.back.model_dump(mode="json"),
                "color_space": d.color_space,
                "state": d.state.model_dump(mode="json", by_alias=True),
            }
            for d in scene.draws
        ],
    }
