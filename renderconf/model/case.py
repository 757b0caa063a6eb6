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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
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


class Problems(ValueError):
    """Every problem one check of a table found, as (key, what was expected) pairs, each key
    relative to the table (``""``: the table itself). A check raises it, instead of a
    ``ValueError("key: what")`` for its first problem, so that :func:`validation_problems`
    reports them all, one line each."""

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        self.problems = problems
        super().__init__("; ".join(f"{k}: {w}" if k else w for k, w in problems))


def raise_problems(problems: list[tuple[str, str]]) -> None:
    """Raise :class:`Problems` when the list is not empty."""
    if problems:
        raise Problems(problems)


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
        raise_problems([(b, f"expected {a} != {b}")
                        for a, b in (("left", "right"), ("bottom", "top"), ("near", "far"))
                        if getattr(self, a) == getattr(self, b)])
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
    def _checked(self) -> Mesh:
        """Every problem of the draw's attributes and of its model matrix, at once."""
        raise_problems(self._normal_matrix() + self._attributes())
        return self

    def _normal_matrix(self) -> list[tuple[str, str]]:
        """Normals are carried by the inverse transpose of the model matrix's upper 3×3
        (reference_impl/transform.py, ``normal_matrix``), for every draw that has them."""
        if self.has_normals and not has_inverse([row[:3] for row in self.model[:3]]):
            return [("model", "expected an invertible matrix (normals use the inverse "
                              "transpose of its upper 3×3)")]
        return []

    def _attributes(self) -> list[tuple[str, str]]:
        """Positions or a generator (exactly one); with a generator no attributes of its own
        and triangles; with positions, one colour and normal per position and whole
        primitives."""
        if (self.positions is None) == (self.generator is None):
            return [("", "expected exactly one of 'positions' or 'generator'")]
        if self.generator is not None:
            made = [("", f"expected no '{key}' with a generator (it makes them)")
                    for key in ("colors", "normals", "indices")
                    if getattr(self, key) is not None]
            if self.primitive != "triangles":
                made.append(("", "expected primitive 'triangles' with a generator"))
            return made
        assert self.positions is not None
        n = len(self.positions)
        if n == 0:
            return [("", "expected at least one position")]
        problems = [(key, f"expected one entry per position ({n}), got {len(values)}")
                    for key in ("colors", "normals")
                    if (values := getattr(self, key)) is not None and len(values) != n]
        return problems + self._index_problems(n)

    def _index_problems(self, n: int) -> list[tuple[str, str]]:
        """Each primitive of ``indices`` has k vertex indices, each below ``n``; without
        ``indices``, ``n`` is a multiple of k (k = :attr:`vertices_per_primitive`)."""
        k = self.vertices_per_primitive
        if self.indices is None:
            return [] if n % k == 0 else [
                ("", f"expected the number of positions ({n}) to be a multiple of {k} for "
                     f"{self.primitive} without 'indices'")]
        problems: list[tuple[str, str]] = []
        for i, prim in enumerate(self.indices):
            bad = [j for j in prim if j >= n]
            if len(prim) != k:
                problems.append((f"indices[{i}]", f"expected {k} vertex indices for "
                                                  f"{self.primitive}, got {len(prim)}"))
            elif bad:
                problems.append((f"indices[{i}]", f"expected indices in 0..{n - 1}, "
                                                  f"got {bad[0]}"))
        return problems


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
        """Every problem of the light at once: :meth:`_placement`, :meth:`_ignored`."""
        raise_problems(self._placement() + self._ignored())
        return self

    def _placement(self) -> list[tuple[str, str]]:
        """A direction (non-zero) for a directional or spot light, a position for a point or
        spot light and none for a directional one, attenuation ``k ≥ 0`` not all zero."""
        problems: list[tuple[str, str]] = []
        if self.type in ("directional", "spot"):
            if self.direction is None:
                problems.append(("direction", f"expected a direction for a {self.type} light"))
            elif math.hypot(*self.direction) == 0:
                problems.append(("direction", "expected a non-zero vector"))
        if self.type in ("point", "spot") and self.position is None:
            problems.append(("position", f"expected a position for a {self.type} light"))
        if self.type == "directional" and self.position is not None:
            problems.append(("position", "expected no position for a directional light "
                                         "(it is at infinity; give its direction)"))
        k = self.attenuation
        if self.type != "directional" and (any(c < 0 for c in k) or not any(c > 0 for c in k)):
            problems.append(("attenuation", "expected [k_c, k_l, k_q] >= 0, not all zero"))
        return problems

    def _ignored(self) -> list[tuple[str, str]]:
        """No key the light's type (or spot model) would ignore; a Mitsuba spot's beam width
        below its cutoff."""
        ignored = {
            "directional": {"spot_model", "spot_cutoff_deg", "spot_exponent",
                            "spot_beam_width_deg", "attenuation"},
            "point": {"direction", "spot_model", "spot_cutoff_deg", "spot_exponent",
                      "spot_beam_width_deg"},
            "spot": {"spot_beam_width_deg"} if self.spot_model == "gl" else {"spot_exponent"},
        }[self.type] & self.model_fields_set
        what = f"spot_model '{self.spot_model}'" if self.type == "spot" else \
            f"a {self.type} light"
        problems = [(key, f"expected no {key} for {what} (it would be ignored)")
                    for key in sorted(ignored)]
        if self.type == "spot" and self.spot_model == "mitsuba":
            bw = self.spot_beam_width_deg
            if bw is None or not bw < self.spot_cutoff_deg:
                problems.append(("spot_beam_width_deg", "expected a beam width < "
                                 "spot_cutoff_deg for spot_model 'mitsuba'"))
        return problems


ShadingModel = Literal["unlit", "phong", "blinn-phong", "gl-fixed-function", "lambert"]


class Shading(_Strict):
    """How fragments get their colour (docs/design.md §2.4)."""

    model: ShadingModel = "unlit"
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
        """Every problem across tables at once (:func:`reference_problems`)."""
        raise_problems(reference_problems(References.of_case(self)))
        return self


@dataclass(frozen=True)
class MeshReferences:
    """What the checks across tables read of one ``[[mesh]]``: the names it gives (None:
    none, or not a name) and whether it is a list of positions without normals."""

    index: int
    material: str | None
    back_material: str | None
    without_normals: bool


@dataclass(frozen=True)
class References:
    """What the checks across tables of a case read; None where the key could not be read,
    which is a problem of its own, reported at that key (nothing is then checked
    against it)."""

    materials: frozenset[str] | None
    shading_model: str | None
    two_sided: bool | None
    clip_camera: bool | None
    meshes: tuple[MeshReferences, ...]

    @classmethod
    def of_case(cls, case: Case) -> References:
        """Those of a validated case."""
        return cls(frozenset(case.materials), case.shading.model, case.shading.two_sided,
                   isinstance(case.camera, ClipCamera),
                   tuple(MeshReferences(i, m.material, m.back_material,
                                        m.generator is None and m.normals is None)
                         for i, m in enumerate(case.mesh)))

    @classmethod
    def of_data(cls, data: Mapping[str, Any]) -> References:
        """Those of a case file's data (the parsed TOML) that failed to validate: each key
        as given (its default when absent) where it is valid by itself, so that the checks
        across tables run beside the problems of each table."""
        shading = data.get("shading", {})
        materials = data.get("materials", {})
        camera = _read(data.get("camera", {"type": "clip"}), "type", None,
                       lambda v: v in CAMERA_TYPES)
        meshes = data.get("mesh")
        return cls(
            frozenset(materials) if isinstance(materials, Mapping) else None,
            _read(shading, "model", "unlit", lambda v: v in get_args(ShadingModel)),
            _read(shading, "two_sided", False, lambda v: isinstance(v, bool)),
            None if camera is None else camera == "clip",
            tuple(MeshReferences(
                i, _read(m, "material", None, _is_str), _read(m, "back_material", None, _is_str),
                "positions" in m and "generator" not in m and "normals" not in m)
                for i, m in enumerate(meshes if isinstance(meshes, list) else [])
                if isinstance(m, Mapping)))


#: The types of ``[camera]`` (the discriminator of :data:`Camera`).
CAMERA_TYPES: tuple[str, ...] = ("clip", "perspective", "orthographic", "matrices")


def _is_str(value: Any) -> bool:
    return isinstance(value, str)


def _read(table: Any, key: str, default: Any, valid: Callable[[Any], bool]) -> Any:
    """A key of a table of a case file's data: its value (``default`` when absent) if
    ``valid``, else None (also when the table is not a table)."""
    if not isinstance(table, Mapping):
        return None
    value = table.get(key, default)
    return value if valid(value) else None


def reference_problems(refs: References) -> list[tuple[str, str]]:
    """Every problem across tables: a mesh's material names are in ``[materials]``, a back
    material comes with two-sided lighting and a lit model, a lit model has a camera that
    places the scene in world space and normals for every list of positions."""
    lit = None if refs.shading_model is None else refs.shading_model != "unlit"
    problems: list[tuple[str, str]] = []
    for mesh in refs.meshes:
        for key in ("material", "back_material"):
            name = getattr(mesh, key)
            if name is not None and refs.materials is not None and name not in refs.materials:
                known = ", ".join(sorted(refs.materials)) or "none defined"
                problems.append((f"mesh[{mesh.index}].{key}", f"expected a name in "
                                 f"[materials] ({known}), got {name!r}"))
        if mesh.back_material is not None and (lit is False or refs.two_sided is False):
            problems.append((f"mesh[{mesh.index}].back_material", "a back material is used "
                             "only under two-sided lighting: expected [shading] two_sided = "
                             "true and a lit model"))
    if lit and refs.clip_camera:
        problems.append(("shading.model", f"'{refs.shading_model}' lights in world space and "
                         "needs a camera of type perspective, orthographic or matrices"))
    if lit:
        problems.extend((f"mesh[{m.index}].normals", "expected per-vertex normals for "
                         f"shading.model '{refs.shading_model}'")
                        for m in refs.meshes if m.without_normals)
    return problems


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
        problems = validation_problems(exc)
        problems += [p for p in reference_problems(References.of_data(data))
                     if p not in problems]
        raise CaseError(file, in_file_order(problems, data)) from None


def validation_problems(exc: ValidationError, prefix: str = "",
                        doc: str = CASE_DOC) -> list[tuple[str, str]]:
    """A pydantic error as (key path, what was expected) pairs, each once; ``prefix`` is
    put before every key (e.g. ``renderers.NAME``) and ``doc`` names the format an unknown
    key is not part of. The branches of a union failing at one key are one problem,
    "A, or B"; the problems one check lists (:class:`Problems`) stay one line each."""
    errors = exc.errors()
    keys = [_key(err["loc"]) for err in errors]
    found: list[tuple[str, list[str]]] = []
    shared: dict[str, int] = {}  # key -> the entry of found that a union's branches share
    for err, at in zip(errors, keys, strict=True):
        if err["type"] == "too_short" and any(k.startswith(f"{at}[") for k in keys):
            continue  # "too few items" only because an item was refused, which is said
        listed = isinstance((err.get("ctx") or {}).get("error"), Problems)
        for key, what in _error_problems(err, doc):
            key = ".".join(k for k in (prefix, key) if k)
            if any(k == key and what in whats for k, whats in found):
                continue
            if key in shared and not listed:
                found[shared[key]][1].append(what)
                continue
            if not listed:
                shared[key] = len(found)
            found.append((key, [what]))
    return [(key, ", or ".join(whats)) for key, whats in found]


def _error_problems(err: Mapping[str, Any], doc: str) -> list[tuple[str, str]]:
    """One pydantic error as (key path, what) pairs: one per problem of a check that listed
    them (:class:`Problems`), else one, whose key a check's ``"key: what"`` message
    extends."""
    key = _key(err["loc"])
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, Problems):
        return [(".".join(k for k in (key, sub) if k), what) for sub, what in cause.problems]
    what = _expected(err, doc)
    sub = _KEY_PREFIX.match(what)
    if sub and err["type"] in ("value_error", "assertion_error"):
        return [(".".join(k for k in (key, sub["key"]) if k), sub["rest"])]
    return [(key, what)]


_KEY_PART = re.compile(r"\[(\d+)\]|([^.\[\]]+)")


def file_position(data: Any, key: str) -> tuple[int, ...]:
    """Where the key path ``key`` (``mesh[1].state.depth``) is in a file's data: for each
    part, its index among its table's keys (in the file's order, which TOML keeps) or its
    array's items; a key the file lacks comes after its table's keys."""
    position: list[int] = []
    node = data
    for match in _KEY_PART.finditer(key):
        index, name = match.groups()
        if index is not None and isinstance(node, list):
            position.append(int(index))
            node = node[int(index)] if int(index) < len(node) else None
        elif name is not None and isinstance(node, Mapping):
            names = list(node)
            position.append(names.index(name) if name in node else len(names))
            node = node.get(name)
        else:
            break
    return tuple(position)


def in_file_order(problems: list[tuple[str, str]],
                  data: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The problems in the order their keys come in the file (:func:`file_position`);
    problems at one key keep their order."""
    return sorted(problems, key=lambda p: file_position(data, p[0]))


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
