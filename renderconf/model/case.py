"""The case model: what a case file may say, checked at load time.

A case is one TOML file (docs/design.md §3). This module turns such a file into a validated,
immutable :class:`Case`, or refuses it with a :class:`CaseError` that names the file, the
key and what was expected. Defaults are OpenGL's: no culling, no depth test, no stencil,
no blending, smooth interpolation, the whole output as viewport, depth range [0, 1], the GL
default material and scene ambient, an infinite viewer.

Conventions fixed here and used everywhere:
- colours are linear light, RGB or RGBA; alpha defaults to 1;
- a light's ``direction`` is the direction the light *travels* (from the light into the
  scene); the course's ``l`` (towards the light) is ``-direction``;
- matrices are 4×4, row-major lists, applied to column vectors (``clip = P @ V @ M @ x``).
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    Strict,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from renderconf.model.features import FEATURES
from renderconf.model.meshfile import MeshData, read_mesh
from renderconf.model.profiles import CaseProfile

Stage = Literal["transform", "culling", "clipping", "rasterization", "interpolation",
                "shading", "visibility", "color"]
CheckName = Literal["coverage", "color", "depth", "perceptual"]
STAGES: tuple[str, ...] = get_args(Stage)
CHECKS: tuple[str, ...] = get_args(CheckName)

#: TOML has arrays, not tuples: a tuple-typed key takes a list. Only the container is lax;
#: its items stay strict (the models below are strict).
LIST_AS_TUPLE = Strict(False)
Vec3 = Annotated[tuple[float, float, float], LIST_AS_TUPLE]
Vec4 = Annotated[tuple[float, float, float, float], LIST_AS_TUPLE]
Mat4 = Annotated[tuple[Vec4, Vec4, Vec4, Vec4], LIST_AS_TUPLE]
Mask4 = Annotated[tuple[bool, bool, bool, bool], LIST_AS_TUPLE]
IDENTITY: Mat4 = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
Colour = Annotated[tuple[float, ...], LIST_AS_TUPLE, Field(min_length=3, max_length=4)]
Position = Annotated[tuple[float, ...], LIST_AS_TUPLE, Field(min_length=3, max_length=4)]
#: The longest case id: ids name files and folders of a report, with room for a suffix.
ID_MAX_LENGTH = 120

CompareFunc = Literal["never", "less", "equal", "lequal", "greater", "notequal", "gequal", "always"]
StencilOp = Literal["keep", "zero", "replace", "incr", "decr", "invert", "incr_wrap", "decr_wrap"]
BlendEquation = Literal["add", "subtract", "reverse_subtract", "min", "max"]
BlendFactor = Literal[
    "zero",
    "one",
    "src_color",
    "one_minus_src_color",
    "dst_color",
    "one_minus_dst_color",
    "src_alpha",
    "one_minus_src_alpha",
    "dst_alpha",
    "one_minus_dst_alpha",
    "constant_color",
    "one_minus_constant_color",
    "constant_alpha",
    "one_minus_constant_alpha",
    "src_alpha_saturate",
]


class CaseError(Exception):
    """A case that cannot be used: which file, which key, what was expected."""

    def __init__(self, file: str | Path | None, problems: list[tuple[str, str]]) -> None:
        self.file = str(file) if file is not None else "<case>"
        self.problems = problems
        super().__init__(self.describe())

    def describe(self) -> str:
        lines = [f"{self.file}: {key}: {what}" if key else f"{self.file}: {what}"
                 for key, what in self.problems]
        return "\n".join(lines)


class _Strict(BaseModel):
    """A table of a case file: no unknown keys, no coercion (``"16"`` or ``true`` is not an
    integer, ``1`` is not a boolean; an integer is a number), no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, strict=True,
                              allow_inf_nan=False)


def has_inverse(rows: Sequence[Sequence[float]]) -> bool:
    """Whether numpy inverts the square matrix ``rows`` to finite numbers, as the reference
    does for normals and for the eye (reference_impl/transform.py, renderconf/model/scene.py)."""
    import numpy as np  # only cases with normals or explicit matrices need it

    try:
        with np.errstate(all="ignore"):
            inverse = np.linalg.inv(np.array(rows, dtype=np.float64))
    except np.linalg.LinAlgError:
        return False
    return bool(np.isfinite(inverse).all())


def _rgba(value: tuple[float, ...], alpha: float = 1.0) -> Vec4:
    return (value[0], value[1], value[2], value[3] if len(value) == 4 else alpha)


class CaseInfo(_Strict):
    """The ``[case]`` table: identity and intent."""

    id: Annotated[str, Field(max_length=ID_MAX_LENGTH,
                             pattern=r"^[a-z0-9_]+(\.[a-z0-9_\-]+)+$")]
    title: Annotated[str, Field(min_length=1)]
    stage: Stage
    why: Annotated[str, Field(min_length=1)]
    checks: Annotated[list[CheckName], Field(min_length=1)]
    requires: list[str] = []
    tags: list[str] = []

    @field_validator("requires")
    @classmethod
    def _known_capabilities(cls, v: list[str]) -> list[str]:
        unknown = [name for name in v if name not in FEATURES]
        if unknown:
            raise ValueError(f"expected capability names from the vocabulary "
                             f"(docs/cases.md), got {', '.join(map(repr, unknown))}")
        return v


class Output(_Strict):
    """The ``[output]`` table: the framebuffer's size, storage and encoding."""

    width: Annotated[int, Field(ge=1, le=8192)]
    height: Annotated[int, Field(ge=1, le=8192)]
    format: Literal["float32", "unorm8"] = "float32"
    encoding: Literal["linear", "srgb", "gamma"] = "linear"
    gamma: Annotated[float, Field(gt=0)] = 2.2
    clear_color: Colour = (0.0, 0.0, 0.0, 1.0)
    clear_depth: Annotated[float, Field(ge=0, le=1)] = 1.0
    #: the depth buffer's format: 32-bit float (GL_DEPTH32F) or 24/16-bit fixed point
    depth_format: Literal["float32", "unorm24", "unorm16"] = "float32"
    clear_stencil: Annotated[int, Field(ge=0, le=255)] = 0

    @field_validator("clear_color")
    @classmethod
    def _clear_rgba(cls, v: tuple[float, ...]) -> Vec4:
        return _rgba(v)


class ClipCamera(_Strict):
    """Positions are given in clip space as they are: P = V = I."""

    type: Literal["clip"] = "clip"


class _LookAt(_Strict):
    eye: Vec3 = (0.0, 0.0, 0.0)
    target: Vec3 = (0.0, 0.0, -1.0)
    up: Vec3 = (0.0, 1.0, 0.0)

    @model_validator(mode="after")
    def _frame(self) -> _LookAt:
        f = [t - e for t, e in zip(self.target, self.eye, strict=True)]
        if math.hypot(*f) == 0:
            raise ValueError("target: expected eye and target to differ")
        cross = (f[1] * self.up[2] - f[2] * self.up[1],
                 f[2] * self.up[0] - f[0] * self.up[2],
                 f[0] * self.up[1] - f[1] * self.up[0])
        if math.hypot(*cross) == 0:
            raise ValueError("up: expected up not parallel to the viewing direction")
        return self


class PerspectiveCamera(_LookAt):
    """gluPerspective + gluLookAt."""

    type: Literal["perspective"]
    fovy_deg: Annotated[float, Field(gt=0, lt=180)]
    aspect: Annotated[float, Field(gt=0)] | None = None
    near: Annotated[float, Field(gt=0)]
    far: float

    @model_validator(mode="after")
    def _depth(self) -> PerspectiveCamera:
        if not self.far > self.near:
            raise ValueError(f"far: expected far > near (got near={self.near}, far={self.far})")
        return self


class OrthographicCamera(_LookAt):
    """glOrtho + gluLookAt."""

    type: Literal["orthographic"]
    left: float
    right: float
    bottom: float
    top: float
    near: float
    far: float

    @model_validator(mode="after")
    def _box(self) -> OrthographicCamera:
        for a, b in (("left", "right"), ("bottom", "top"), ("near", "far")):
            if getattr(self, a) == getattr(self, b):
                raise ValueError(f"{b}: expected {a} != {b}")
        return self


class MatricesCamera(_Strict):
    """Explicit matrices, row-major: clip = projection @ view @ model @ x."""

    type: Literal["matrices"]
    projection: Mat4
    view: Mat4 = IDENTITY

    @model_validator(mode="after")
    def _view_inverse(self) -> MatricesCamera:
        if not has_inverse(self.view):
            raise ValueError("view: expected an invertible matrix (the eye position and the "
                             "viewer direction come from its inverse)")
        return self


Camera = Annotated[
    ClipCamera | PerspectiveCamera | OrthographicCamera | MatricesCamera,
    Field(discriminator="type"),
]


class UVSphere(_Strict):
    """A UV sphere: ``rings`` bands of latitude, ``segments`` of longitude, outward normals."""

    type: Literal["uv_sphere"]
    radius: Annotated[float, Field(gt=0)] = 1.0
    rings: Annotated[int, Field(ge=2, le=1024)] = 16
    segments: Annotated[int, Field(ge=3, le=2048)] = 32
    center: Vec3 = (0.0, 0.0, 0.0)
    color: Colour = (1.0, 1.0, 1.0, 1.0)


class Grid(_Strict):
    """A ``size`` rectangle in the z = 0 plane, centred at the origin, split into nx × ny
    quads of two CCW triangles each, normal +z."""

    type: Literal["grid"]
    size: Annotated[tuple[float, float], LIST_AS_TUPLE] = (2.0, 2.0)
    nx: Annotated[int, Field(ge=1, le=4096)] = 1
    ny: Annotated[int, Field(ge=1, le=4096)] = 1
    color: Colour = (1.0, 1.0, 1.0, 1.0)


class RandomTriangles(_Strict):
    """``count`` small triangles at reproducible random places in clip space (x, y in
    [-1, 1], z in [-1, 1], w = 1), each ``size`` wide in NDC, random colours; for scale
    tests. The generator is numpy's PCG64 seeded with ``seed``."""

    type: Literal["random_triangles"]
    count: Annotated[int, Field(ge=1, le=10_000_000)]
    size: Annotated[float, Field(gt=0)] = 0.02
    seed: Annotated[int, Field(ge=0)] = 0  # PCG64 takes no negative seed


class MeshFile(_Strict):
    """A triangle mesh read from an OBJ, PLY or glTF file (renderconf/model/meshfile.py):
    ``path`` relative to the case file's folder; every vertex gets ``color``. The file is
    read while the case is validated (the folder comes in the validation context), and its
    arrays are kept with the model, read-only, as :attr:`data`."""

    type: Literal["file"]
    path: Annotated[str, Field(min_length=1)]
    color: Colour = (1.0, 1.0, 1.0, 1.0)
    _data: MeshData | None = PrivateAttr(None)

    @model_validator(mode="after")
    def _read(self, info: ValidationInfo) -> MeshFile:
        folder = (info.context or {}).get("folder")
        self._data = read_mesh(self.path, folder)
        return self

    @property
    def data(self) -> MeshData:
        """The file's positions, normals, triangles and SHA-256."""
        assert self._data is not None  # set by the validator
        return self._data


Generator = Annotated[UVSphere | Grid | RandomTriangles | MeshFile,
                      Field(discriminator="type")]


class DepthState(_Strict):
    test: bool = False
    func: CompareFunc = "less"
    write: bool = True


class StencilState(_Strict):
    test: bool = False
    func: CompareFunc = "always"
    ref: Annotated[int, Field(ge=0, le=255)] = 0
    read_mask: Annotated[int, Field(ge=0, le=255)] = 255
    write_mask: Annotated[int, Field(ge=0, le=255)] = 255
    fail: StencilOp = "keep"
    depth_fail: StencilOp = "keep"
    pass_: StencilOp = Field("keep", alias="pass")


class BlendState(_Strict):
    enabled: bool = False
    equation: BlendEquation = "add"
    equation_alpha: BlendEquation | None = None
    src: BlendFactor = "one"
    dst: BlendFactor = "zero"
    src_alpha: BlendFactor | None = None
    dst_alpha: BlendFactor | None = None
    constant: Colour = (0.0, 0.0, 0.0, 0.0)
    space: Literal["linear", "encoded"] = "linear"

    @field_validator("constant")
    @classmethod
    def _const_rgba(cls, v: tuple[float, ...]) -> Vec4:
        return _rgba(v)


class State(_Strict):
    """Fixed-function state of a draw (docs/design.md §3 ``[state]``)."""

    cull: Literal["none", "back", "front", "front_and_back"] = "none"
    front_face: Literal["ccw", "cw"] = "ccw"
    depth: DepthState = DepthState()
    stencil: StencilState = StencilState()
    blend: BlendState = BlendState()
    color_mask: Mask4 = (True, True, True, True)
    line_width: Annotated[float, Field(gt=0, le=64)] = 1.0
    point_size: Annotated[float, Field(gt=0, le=64)] = 1.0
    viewport: Annotated[tuple[int, int, int, int], LIST_AS_TUPLE] | None = None
    depth_range: Annotated[tuple[float, float], LIST_AS_TUPLE] = (0.0, 1.0)

    @field_validator("viewport")
    @classmethod
    def _viewport(cls, v: tuple[int, int, int, int] | None) -> tuple[int, int, int, int] | None:
        if v is not None and (v[2] <= 0 or v[3] <= 0):
            raise ValueError("expected [x, y, width, height] with width and height > 0")
        return v

    @field_validator("depth_range")
    @classmethod
    def _depth_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not all(0.0 <= d <= 1.0 for d in v):
            raise ValueError("expected [near, far] each in [0, 1]")
        return v


class Mesh(_Strict):
    """One draw call: a primitive list with per-vertex attributes and its own state."""

    primitive: Literal["triangles", "lines", "points"] = "triangles"
    name: str | None = None
    positions: list[Position] | None = None
    colors: list[Colour] | None = None
    normals: list[Vec3] | None = None
    indices: list[list[Annotated[int, Field(ge=0)]]] | None = None
    model: Mat4 = IDENTITY
    material: str | None = None
    #: the GL_BACK material under two-sided lighting (GL 2.1 §2.14.1); default: ``material``
    back_material: str | None = None
    #: what ``colors`` (or a generator's ``color``) are given in: linear sRGB, or CIE 1931
    #: XYZ tristimulus values (D65-relative, white Y = 1), which a renderer converts
    color_space: Literal["linear-srgb", "cie-xyz"] = "linear-srgb"
    generator: Generator | None = None
    state: State = State()

    @property
    def vertices_per_primitive(self) -> int:
        return {"triangles": 3, "lines": 2, "points": 1}[self.primitive]

    @property
    def has_normals(self) -> bool:
        """Whether the draw carries normals: given, made by a sphere or grid generator, or
        read from a model file (the file's, or trimesh's)."""
        return self.normals is not None or isinstance(self.generator,
                                                      UVSphere | Grid | MeshFile)

    @model_validator(mode="after")
    def _normal_matrix(self) -> Mesh:
        """Normals are carried by the inverse transpose of the model matrix's upper 3×3
        (reference_impl/transform.py, ``normal_matrix``), for every draw that has them."""
        if self.has_normals and not has_inverse([row[:3] for row in self.model[:3]]):
            raise ValueError("model: expected an invertible matrix (normals use the inverse "
                             "transpose of its upper 3×3)")
        return self

    @model_validator(mode="after")
    def _attributes(self) -> Mesh:
        if (self.positions is None) == (self.generator is None):
            raise ValueError("expected exactly one of 'positions' or 'generator'")
        if self.generator is not None:
            for key in ("colors", "normals", "indices"):
                if getattr(self, key) is not None:
                    raise ValueError(f"expected no '{key}' with a generator (it makes them)")
            if self.primitive != "triangles":
                raise ValueError("expected primitive 'triangles' with a generator")
            return self
        assert self.positions is not None
        n = len(self.positions)
        if n == 0:
            raise ValueError("expected at least one position")
        for key in ("colors", "normals"):
            values = getattr(self, key)
            if values is not None and len(values) != n:
                raise ValueError(f"{key}: expected one entry per position "
                                 f"({n}), got {len(values)}")
        k = self.vertices_per_primitive
        if self.indices is None:
            if n % k:
                raise ValueError(f"expected the number of positions ({n}) to be a multiple "
                                 f"of {k} for {self.primitive} without 'indices'")
        else:
            for i, prim in enumerate(self.indices):
                if len(prim) != k:
                    raise ValueError(f"indices[{i}]: expected {k} vertex indices for "
                                     f"{self.primitive}, got {len(prim)}")
                bad = [j for j in prim if j >= n]
                if bad:
                    raise ValueError(f"indices[{i}]: expected indices in 0..{n - 1}, got {bad[0]}")
        return self


class Material(_Strict):
    """Phong / GL material; defaults are GL's (glMaterial)."""

    ambient: Colour = (0.2, 0.2, 0.2, 1.0)
    diffuse: Colour = (0.8, 0.8, 0.8, 1.0)
    specular: Colour = (0.0, 0.0, 0.0, 1.0)
    emission: Colour = (0.0, 0.0, 0.0, 1.0)
    shininess: Annotated[float, Field(ge=0)] = 0.0

    @field_validator("ambient", "diffuse", "specular", "emission")
    @classmethod
    def _mat_rgba(cls, v: tuple[float, ...]) -> Vec4:
        return _rgba(v)


class Light(_Strict):
    """A light (the ``[[light]]`` array); defaults are GL's for GL_LIGHT0, in world space.

    - ``directional``: ``direction`` (where the light travels);
    - ``point``: ``position``, attenuation ``1 / (k_c + k_l d + k_q d²)``;
    - ``spot``: a point light with ``direction``; ``spot_model = "gl"`` uses
      ``spot_cutoff_deg`` and ``spot_exponent``; ``"mitsuba"`` uses ``spot_cutoff_deg`` and
      ``spot_beam_width_deg`` (flat inside the beam, linear in angle to 0 at the cutoff).
    """

    type: Literal["directional", "point", "spot"]
    direction: Vec3 | None = None
    position: Vec3 | None = None
    ambient: Vec3 = (0.0, 0.0, 0.0)
    diffuse: Vec3 = (1.0, 1.0, 1.0)
    specular: Vec3 = (1.0, 1.0, 1.0)
    attenuation: Vec3 = (1.0, 0.0, 0.0)
    spot_model: Literal["gl", "mitsuba"] = "gl"
    spot_cutoff_deg: Annotated[float, Field(gt=0, le=90)] = 90.0
    spot_exponent: Annotated[float, Field(ge=0)] = 0.0
    spot_beam_width_deg: Annotated[float, Field(ge=0, le=90)] | None = None

    @model_validator(mode="after")
    def _geometry(self) -> Light:
        if self.type in ("directional", "spot"):
            if self.direction is None:
                raise ValueError(f"direction: expected a direction for a {self.type} light")
            if math.hypot(*self.direction) == 0:
                raise ValueError("direction: expected a non-zero vector")
        if self.type in ("point", "spot") and self.position is None:
            raise ValueError(f"position: expected a position for a {self.type} light")
        if self.type == "directional" and self.position is not None:
            raise ValueError("position: expected no position for a directional light "
                             "(it is at infinity; give its direction)")
        if any(k < 0 for k in self.attenuation) or not any(k > 0 for k in self.attenuation):
            raise ValueError("attenuation: expected [k_c, k_l, k_q] >= 0, not all zero")
        given = self.model_fields_set
        ignored = {
            "directional": {"spot_model", "spot_cutoff_deg", "spot_exponent",
                            "spot_beam_width_deg", "attenuation"},
            "point": {"direction", "spot_model", "spot_cutoff_deg", "spot_exponent",
                      "spot_beam_width_deg"},
            "spot": {"spot_beam_width_deg"} if self.spot_model == "gl" else {"spot_exponent"},
        }[self.type] & given
        if ignored:
            key = sorted(ignored)[0]
            what = f"spot_model '{self.spot_model}'" if self.type == "spot" else \
                f"a {self.type} light"
            raise ValueError(f"{key}: expected no {key} for {what} (it would be ignored)")
        if self.type == "spot" and self.spot_model == "mitsuba":
            bw = self.spot_beam_width_deg
            if bw is None or not bw < self.spot_cutoff_deg:
                raise ValueError("spot_beam_width_deg: expected a beam width < spot_cutoff_deg for "
                                 "spot_model 'mitsuba'")
        return self


class Shading(_Strict):
    """How fragments get their colour (docs/design.md §2.4)."""

    model: Literal["unlit", "phong", "blinn-phong", "gl-fixed-function", "lambert"] = "unlit"
    frequency: Literal["per-vertex", "per-fragment"] = "per-fragment"
    interpolation: Literal["smooth", "noperspective", "flat"] = "smooth"
    scene_ambient: Colour = (0.2, 0.2, 0.2, 1.0)
    hdr: Literal["clamp", "max-normalize", "none"] = "clamp"
    viewer: Literal["infinite", "local"] = "infinite"
    color_material: Literal[
        "none", "ambient", "diffuse", "specular", "emission", "ambient_and_diffuse"
    ] = "none"
    #: GL_LIGHT_MODEL_TWO_SIDE (GL 2.1 §2.14.1): a back-facing polygon is lit with the
    #: reversed normal and the back material; false, it is lit like the front
    two_sided: bool = False
    #: GL_NORMALIZE: normals are renormalized after the normal matrix (and, per fragment,
    #: after interpolation); false, they are used with the length they have
    normalize: bool = True

    @field_validator("scene_ambient")
    @classmethod
    def _amb_rgba(cls, v: tuple[float, ...]) -> Vec4:
        return _rgba(v)


class Tolerance(_Strict):
    """Precision model for the value intervals (docs/precision.md).

    ``profile`` names the defaults; any override must come with its ``reason``.
    """

    profile: CaseProfile = "strict"
    color_abs: Annotated[float, Field(ge=0)] | None = None
    color_rel: Annotated[float, Field(ge=0)] | None = None
    position_px: Annotated[float, Field(ge=0, le=4)] | None = None
    depth_abs: Annotated[float, Field(ge=0)] | None = None
    reason: str | None = None

    @model_validator(mode="after")
    def _reasoned(self) -> Tolerance:
        overridden = [k for k in ("color_abs", "color_rel", "position_px", "depth_abs")
                      if getattr(self, k) is not None]
        if overridden and not self.reason:
            raise ValueError(f"reason: expected the reason for the override of "
                             f"{', '.join(overridden)}")
        return self


class Grading(_Strict):
    category: str | None = None
    points: Annotated[float, Field(ge=0)] = 1.0


class Case(_Strict):
    """A whole case file."""

    case: CaseInfo
    output: Output
    camera: Camera = ClipCamera()
    mesh: Annotated[list[Mesh], Field(min_length=1)]
    materials: dict[str, Material] = {}
    light: list[Light] = []
    shading: Shading = Shading()
    state: State = State()
    tolerance: Tolerance = Tolerance()
    grading: Grading = Grading()

    @property
    def id(self) -> str:
        return self.case.id

    @property
    def content_key(self) -> str:
        """The id and a hash of the whole content: what caches of rendered frames are keyed
        by, so that two versions of a case never share one. The content is the case's JSON
        and the SHA-256 of each model file it reads (a changed model is a changed case)."""
        files = "".join("\0" + m.generator.data.sha256 for m in self.mesh
                        if isinstance(m.generator, MeshFile))
        content = self.model_dump_json() + files
        return self.id + "\0" + hashlib.sha256(content.encode()).hexdigest()

    @property
    def stage(self) -> str:
        return self.case.stage

    @model_validator(mode="after")
    def _references(self) -> Case:
        lit = self.shading.model != "unlit"
        for i, mesh in enumerate(self.mesh):
            for key in ("material", "back_material"):
                name = getattr(mesh, key)
                if name is not None and name not in self.materials:
                    known = ", ".join(sorted(self.materials)) or "none defined"
                    raise ValueError(f"mesh[{i}].{key}: expected a name in [materials] "
                                     f"({known}), got {name!r}")
            if mesh.back_material is not None and not (lit and self.shading.two_sided):
                raise ValueError(f"mesh[{i}].back_material: a back material is used only "
                                 "under two-sided lighting: expected [shading] two_sided = "
                                 "true and a lit model")
        if lit and isinstance(self.camera, ClipCamera):
            raise ValueError(f"shading.model: '{self.shading.model}' lights in world space "
                             "and needs a camera of type perspective, orthographic or matrices")
        if lit:
            for i, mesh in enumerate(self.mesh):
                if mesh.generator is None and mesh.normals is None:
                    raise ValueError(f"mesh[{i}].normals: expected per-vertex normals for "
                                     f"shading.model '{self.shading.model}'")
        return self


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge ``over`` into ``base`` (tables merge key by key; other values replace)."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


#: What an unknown key is not part of, in a case file's errors.
CASE_DOC = "the case format; see docs/cases.md"
_UNION_TAG = re.compile(r"^(constrained-\w+|literal\[.*\]|function-[\w-]+\[.*\]|int|float|str|"
                        r"bool|none|list\[.*\]|dict\[.*\]|tuple\[.*\])$")


def _key(loc: tuple[int | str, ...]) -> str:
    """Render a pydantic location as a TOML-ish key path: ``mesh[0].positions[2]``."""
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            if _UNION_TAG.match(str(item)) or item == "[key]":  # a union's branch tried;
                continue  # a table's key (not its value) refused
            if item in ("ClipCamera", "PerspectiveCamera", "OrthographicCamera",
                        "MatricesCamera", "clip", "perspective", "orthographic", "matrices",
                        "uv_sphere", "grid", "random_triangles", "file"):
                continue
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def _expected(error: Mapping[str, Any], doc: str = CASE_DOC) -> str:
    """What was expected at the key, in the file's words: pydantic's "Input should be a
    valid integer" reads "expected a valid integer (got '16')"."""
    msg = str(error["msg"])
    msg = msg.removeprefix("Value error, ")
    if msg.startswith("Input should be "):
        msg = "expected " + msg.removeprefix("Input should be ")
    if error["type"] == "extra_forbidden":
        return f"unknown key (not part of {doc})"
    if error["type"] == "missing":
        return "required key is missing"
    got = error.get("input")
    if error["type"] == "string_too_long" and isinstance(got, str):
        return f"expected at most {error['ctx']['max_length']} characters, got {len(got)}"
    if error["type"] not in ("value_error", "assertion_error") and not isinstance(
            got, (dict, list)):
        return f"{msg} (got {got!r})"
    return msg


_KEY_PREFIX = re.compile(r"^(?P<key>[a-z_]+(\[\d+\])?(\.[a-z_]+(\[\d+\])?)*): (?P<rest>.+)$",
                         re.DOTALL)


def parse_case(data: Mapping[str, Any], file: str | Path | None = None) -> Case:
    """Validate a case given as a mapping (the parsed TOML), with mesh states merged over
    the case's ``[state]``. A model file's relative path (``generator = {type = "file"}``)
    is relative to ``file``'s folder, and refused when ``file`` is None."""
    data = dict(data)
    folder = None if file is None else Path(file).parent
    base_state = data.get("state", {})
    if isinstance(base_state, Mapping) and isinstance(data.get("mesh"), list):
        data["mesh"] = [
            _merge(m, {"state": _merge(base_state, m.get("state", {}))})
            if isinstance(m, Mapping) and isinstance(m.get("state", {}), Mapping) else m
            for m in data["mesh"]
        ]
    try:
        return Case.model_validate(data, context={"folder": folder})
    except ValidationError as exc:
        raise CaseError(file, validation_problems(exc)) from None


def validation_problems(exc: ValidationError, prefix: str = "",
                        doc: str = CASE_DOC) -> list[tuple[str, str]]:
    """A pydantic error as (key path, what was expected) pairs, each once; ``prefix`` is
    put before every key (e.g. ``renderers.NAME``) and ``doc`` names the format an unknown
    key is not part of."""
    problems: list[tuple[str, str]] = []
    errors = exc.errors()
    keys = [_key(err["loc"]) for err in errors]
    for err in errors:
        key, what = _key(err["loc"]), _expected(err, doc)
        if err["type"] == "too_short" and any(k.startswith(f"{key}[") for k in keys):
            continue  # "too few items" only because an item was refused, which is said
        sub = _KEY_PREFIX.match(what)
        if sub and err["type"] in ("value_error", "assertion_error"):
            key = ".".join(k for k in (key, sub["key"]) if k)
            what = sub["rest"]
        key = ".".join(k for k in (prefix, key) if k)
        if (key, what) not in problems:
            problems.append((key, what))
    # the branches of a union failing at one key are one problem: "A, or B"
    merged: dict[str, list[str]] = {}
    for key, what in problems:
        merged.setdefault(key, []).append(what)
    return [(key, ", or ".join(whats)) for key, whats in merged.items()]


def load_case(path: str | Path) -> Case:
    """Read and validate one case file; raises :class:`CaseError`."""
    return parse_case(read_toml(path), path)


def read_toml(path: str | Path, error: type[CaseError] = CaseError,
              shown: str | Path | None = None) -> dict[str, Any]:
    """Read a TOML file (a case, a renderer description, a rubric); a file that cannot be
    read or parsed raises ``error`` (a :class:`CaseError`) naming it as ``shown`` (default:
    its path)."""
    path = Path(path)
    shown = path if shown is None else shown
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(shown, [("", f"cannot read the file ({exc.strerror or exc})")]) from None
    except UnicodeDecodeError:
        raise error(shown, [("", "expected a UTF-8 text file")]) from None
    except ValueError as exc:  # e.g. a NUL in the path
        raise error(shown, [("", f"cannot read the file ({exc})")]) from None
    except MemoryError:
        raise error(shown, [("", "cannot read the file (too large to hold in memory)")]) from None
    return parse_toml(text, error, shown)


def parse_toml(text: str, error: type[CaseError] = CaseError,
               shown: str | Path | None = None) -> dict[str, Any]:
    """Parse TOML text; what tomllib cannot parse raises ``error`` naming ``shown``: a
    syntax error, and nesting deeper than its recursion can follow (``[[[[…]]]]``)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(shown, [("", f"not valid TOML: {exc}")]) from None
    except RecursionError:
        raise error(shown, [("", "not valid TOML: nesting too deep")]) from None
    except MemoryError:
        raise error(shown, [("", "not valid TOML: too large to parse")]) from None
    except ValueError as exc:  # any other value tomllib cannot make
        raise error(shown, [("", f"not valid TOML: {exc}")]) from None
