"""External renderers described in a file: ``[renderers.NAME]`` tables (docs/external.md).

A renderer table says how to run the program and what it claims::

    [renderers.minirast]
    command = "build/minirast {job}"     # relative paths: against this file's folder
    protocol = 2                         # the job protocol's version (default 1)
    [renderers.minirast.capabilities]
    features = ["unorm8-output", "perspective-camera", "phong", "per-fragment-lighting"]
    subpixel_bits = 8                    # or "float" for an unsnapped renderer
    tie_rule = "left-bottom"
    [renderers.minirast.limits]
    wall_s = 10                          # seconds of wall time per case
    memory_mb = 1024                     # memory of all its processes together
    cpu_s = 10                           # CPU seconds
    output_mb = 64                       # all the files it writes, together
    processes = 64                       # processes at once, itself included

The same table, without the ``renderers.NAME`` prefix, describes one program given as
``--target external:COMMAND`` (all defaults) or a student's submission. What a renderer
claims decides which cases it is given (the others are ``not-supported``) and the reference
it is judged against.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from renderconf.errors import UsageError
from renderconf.model.case import CaseError, read_toml, validation_problems
from renderconf.model.features import FEATURES
from renderconf.model.precision import (
    DEFAULT_SUBPIXEL_BITS,
    DEFAULT_TIE_RULE,
    MAX_SUBPIXEL_BITS,
    TIE_RULES,
    Precision,
)
from renderconf.model.profiles import CaseProfile
from renderconf.running import sandbox

FORMAT_DOC = "the renderer format; see docs/external.md"
#: The renderer file read when none is named and it exists.
DEFAULT_CONFIG = Path("renderconf.toml")
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
#: what an environment variable's name may be (POSIX's portable names)
ENV_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: the versions of the job protocol a renderer may speak (its ``protocol``)
PROTOCOLS = (1, 2)
#: the first version whose job says where to write the depth buffer
DEPTH_PROTOCOL = 2


class _Strict(BaseModel):
    """A table of a renderer file: no unknown keys, no coercion (``"10"`` or ``true`` is not
    a number, ``1`` is not a boolean; an integer is a number), no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


#: What a renderer file says for a rasterizer whose tie rule it does not know.
UNKNOWN_TIE_RULE = "unknown"


class Claims(_Strict):
    """What a renderer says it can express and how it rasterizes."""

    #: the capability names it implements (renderconf/model/features.py); None: all of them
    #: (but alpha-output when float cases are written as PFM)
    features: list[str] | None = None
    #: its fixed-point subpixel precision, or "float" (no snapping: a ray tracer)
    subpixel_bits: Annotated[int, Field(ge=0, le=MAX_SUBPIXEL_BITS)] | Literal["float"] = \
        DEFAULT_SUBPIXEL_BITS
    #: the rule for pixel centres exactly on an edge (renderconf/model/precision.py), or
    #: "unknown": every such centre may then go either way (docs/precision.md)
    tie_rule: str = DEFAULT_TIE_RULE
    #: a tolerance profile every case is judged with (e.g. "perceptual")
    judged_as: CaseProfile | None = None
    informative: bool = False

    @field_validator("features")
    @classmethod
    def _known(cls, v: list[str] | None) -> list[str] | None:
        unknown = [f for f in v or () if f not in FEATURES]
        if unknown:
            raise ValueError(f"unknown feature(s) {', '.join(map(repr, unknown))}; expected "
                             f"names from: {', '.join(FEATURES)}")
        return v

    @field_validator("tie_rule")
    @classmethod
    def _tie(cls, v: str) -> str:
        if v not in TIE_RULES and v != UNKNOWN_TIE_RULE:
            raise ValueError(f"expected one of {', '.join(TIE_RULES)} or "
                             f"{UNKNOWN_TIE_RULE!r}, got {v!r}")
        return v

    @property
    def precision(self) -> Precision:
        """What it claims about its rasterizer (``"float"``: unsnapped; ``"unknown"``: no
        tie rule)."""
        bits = self.subpixel_bits
        tie = None if self.tie_rule == UNKNOWN_TIE_RULE else self.tie_rule
        return Precision(None if bits == "float" else bits, tie)


_DEFAULT_LIMITS = sandbox.Limits()


class Limits(_Strict):
    """What one run of the program may use, as a file may say it: the bounds of
    :class:`renderconf.running.sandbox.Limits`, with its defaults."""

    wall_s: Annotated[float, Field(gt=0, le=3600)] = _DEFAULT_LIMITS.wall_s
    cpu_s: Annotated[float, Field(gt=0, le=3600)] | None = None  # default: wall_s
    memory_mb: Annotated[int, Field(ge=16, le=1 << 20)] = _DEFAULT_LIMITS.memory_mb
    output_mb: Annotated[int, Field(ge=1, le=1 << 14)] = _DEFAULT_LIMITS.output_mb
    processes: Annotated[int, Field(ge=1, le=1 << 15)] = _DEFAULT_LIMITS.processes


class RendererSpec(_Strict):
    """One external renderer: its command, what it claims, its limits."""

    command: Annotated[str, Field(min_length=1)]
    capabilities: Claims = Claims()
    limits: Limits = Limits()
    #: environment variables passed to the program (the rest of the environment is not)
    env: dict[str, str] = {}
    #: the file format of float cases: PFM (RGB) or OpenEXR (RGB or RGBA)
    float_format: Literal["pfm", "exr"] = "pfm"
    #: the version of the job protocol it speaks (docs/external.md): 1 returns colour, 2
    #: colour and, where it claims depth-readback, the depth buffer
    protocol: int = 1

    @field_validator("command")
    @classmethod
    def _command(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("expected a command line")
        if "\0" in v:
            raise ValueError("expected a command line without NUL characters")
        return v

    @field_validator("protocol")
    @classmethod
    def _protocol(cls, v: int) -> int:
        if v not in PROTOCOLS:
            raise ValueError(f"expected {' or '.join(map(str, PROTOCOLS))} (the version of "
                             f"the job protocol), got {v!r}")
        return v

    @field_validator("env")
    @classmethod
    def _env(cls, v: dict[str, str]) -> dict[str, str]:
        for key, value in v.items():
            if not ENV_NAME.match(key):
                raise ValueError(f"expected variable names of letters, digits and _ (not "
                                 f"starting with a digit), got {key!r}")
            if "\0" in value:
                raise ValueError(f"expected values without NUL characters ({key})")
        return v

    @model_validator(mode="after")
    def _alpha(self) -> RendererSpec:
        if self.float_format == "pfm" and "alpha-output" in (self.capabilities.features or ()):
            raise ValueError("capabilities.features: alpha-output needs float_format = 'exr' "
                             "(PFM has no alpha channel)")
        if self.protocol < DEPTH_PROTOCOL and "depth-readback" in (
                self.capabilities.features or ()):
            raise ValueError(f"capabilities.features: depth-readback needs protocol = "
                             f"{DEPTH_PROTOCOL} (protocol {self.protocol} returns colour "
                             "only)")
        return self

    def claimed(self) -> set[str]:
        """The features it claims; by default all but those its float format cannot
        carry (alpha, in PFM) and those its protocol cannot (depth, before protocol 2)."""
        if self.capabilities.features is not None:
            return set(self.capabilities.features)
        return set(FEATURES) - ({"alpha-output"} if self.float_format == "pfm" else set()) \
            - ({"depth-readback"} if self.protocol < DEPTH_PROTOCOL else set())


def parse_renderer(table: Mapping[str, Any], *, file: str | Path | None = None,
                   key: str = "", base_dir: str | Path | None = None) -> dict[str, Any]:
    """Validate one renderer table; return the options for
    ``adapters.create(NAME, options)``. Errors name ``file`` and the key under ``key``."""
    try:
        spec = RendererSpec.model_validate(dict(table))
    except ValidationError as exc:
        raise CaseError(file, validation_problems(exc, key, FORMAT_DOC)) from None
    options = spec.model_dump()
    options["capabilities"]["features"] = sorted(spec.claimed())
    options["base_dir"] = str(Path(base_dir).resolve()) if base_dir is not None else None
    return options


def load_config(path: str | Path) -> dict[str, dict[str, Any]]:
    """The renderers of a file's ``[renderers.NAME]`` tables: name → adapter options.
    Relative commands are resolved against the file's folder."""
    path = Path(path)
    data = read_toml(path)
    unknown = [k for k in data if k != "renderers"]
    if unknown:
        raise CaseError(path, [(k, f"unknown key (not part of {FORMAT_DOC})")
                               for k in unknown])
    tables = data.get("renderers")
    if not isinstance(tables, Mapping) or not tables:
        raise CaseError(path, [("renderers", "expected one or more [renderers.NAME] tables")])
    out: dict[str, dict[str, Any]] = {}
    problems: list[tuple[str, str]] = []
    for name, table in tables.items():
        key = f"renderers.{name}"
        if not NAME_PATTERN.match(name):
            problems.append((key, "expected a name of letters, digits, '_', '.', '-'"))
            continue
        if not isinstance(table, Mapping):
            problems.append((key, "expected a table"))
            continue
        try:
            out[name] = parse_renderer(table, file=path, key=key, base_dir=path.parent)
        except CaseError as exc:
            problems.extend(exc.problems)
    if problems:
        raise CaseError(path, problems)
    return out


def resolve_targets(names: list[str] | None, config: Path | None = None, *,
                    hide: tuple[Path, ...] | list[Path] = (), option: str = "--targets",
                    every: bool = False) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """The targets ``names`` asks for (when None: the default built-in ones — all of them
    with ``every``, all but :data:`renderconf.adapters.OPT_IN` without — and every renderer
    of the config), and the adapter options of the external ones: their renderer table, and
    ``hide`` — folders they must never see (the report being written, hidden cases).
    The config is the file ``config`` (which must exist), or :data:`DEFAULT_CONFIG` when it
    exists. Unknown names and renderers named like built-in targets raise
    :class:`UsageError`."""
    from renderconf import adapters
    renderers: dict[str, dict[str, Any]] = {}
    if config is None and DEFAULT_CONFIG.is_file():
        config = DEFAULT_CONFIG
    if config is not None:
        renderers = load_config(config)
        clash = [n for n in renderers if n in adapters.TARGETS]
        if clash:
            raise UsageError(f"{config}: renderers.{clash[0]}: the name of a built-in "
                             "target; expected another name")
    if names is None:
        names = ((adapters.target_names() if every else adapters.default_targets())
                 + list(renderers))
    names = list(dict.fromkeys(names))
    unknown = [t for t in names if not (adapters.is_target(t) or t in renderers)]
    if unknown or not names:
        raise UsageError(f"{option}: unknown target(s) {', '.join(unknown) or '(none)'}; "
                         f"known targets: {', '.join([*adapters.TARGETS, *renderers])}, "
                         "external:COMMAND for any program, or module:Factory for an "
                         "adapter of your own")
    options: dict[str, dict[str, Any]] = {}
    for name in names:
        if name in renderers or name.startswith(adapters.EXTERNAL_PREFIX):
            options[name] = {**renderers.get(name, {}),
                             "hide": [str(Path(p).resolve()) for p in hide]}
    return names, options
