"""Submissions: a folder with a ``submission.toml``, as the target its cases run on.

The file is a command (a renderer table of docs/external.md, without the ``renderers.NAME``
prefix, plus an optional ``build``) or a pair of shaders (graded on the moderngl target),
checked like a case file (renderconf/model/case.py): :class:`CommandSubmission` and
:class:`ShaderSubmission`. A problem with it is an error of that submission
(:attr:`Submission.error`), never an exception: the other submissions are graded. A
submission that says how it is to be judged (``judged_as``, ``informative``) is refused:
that is the rubric's decision (docs/security.md). What a command submission declines (a
feature it does not claim, its own not-supported answer) is :func:`declined_cases`: those
earn nothing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import ValidationError

from renderconf.errors import UsageError
from renderconf.model.case import LIST_AS_TUPLE, Case, CaseError, read_toml, validation_problems
from renderconf.running.renderers import RendererSpec
from renderconf.running.results import Result

from .exports import GRADEBOOK
from .values import Strict, non_finite, rule

SUBMISSION_FILE = "submission.toml"
SUBMISSION_DOC = "the submission format; see docs/grading.md"
#: the target name of a command submission in its report
COMMAND_TARGET = "submission"
#: Claims of a submission.toml that choose how it is judged, not what it can render.
JUDGING_CLAIMS = ("judged_as", "informative")


class ShaderSubmission(Strict):
    """``shaders = [VERTEX, FRAGMENT]``: two files of the submission folder."""

    shaders: Annotated[tuple[str, str], LIST_AS_TUPLE, rule(
        "expected [\"VERTEX.vert\", \"FRAGMENT.frag\"], two file names",
        lambda v: isinstance(v, list) and len(v) == 2
        and all(isinstance(s, str) and s for s in v), tuple)]


class WebGLShaderSubmission(Strict):
    """``webgl_shaders = [VERTEX, FRAGMENT]``: two GLSL ES 3.00 files of the submission
    folder, graded on the webgl target."""

    webgl_shaders: Annotated[tuple[str, str], LIST_AS_TUPLE, rule(
        "expected [\"VERTEX.vert\", \"FRAGMENT.frag\"], two file names",
        lambda v: isinstance(v, list) and len(v) == 2
        and all(isinstance(s, str) and s for s in v), tuple)]


#: a shader submission's key → the model that reads it and the target it is graded on
SHADER_KEYS: dict[str, tuple[type[Strict], str]] = {
    "shaders": (ShaderSubmission, "moderngl"),
    "webgl_shaders": (WebGLShaderSubmission, "webgl"),
}


class CommandSubmission(RendererSpec):
    """A program run on every case (docs/external.md), with the ``build`` that makes it
    (run once, in the sandbox, in a copy of the folder)."""

    build: Annotated[str, rule("expected a command line, e.g. \"make\"",
                               lambda v: isinstance(v, str) and bool(v.strip()))] | None = None


#: every key a submission.toml may have
SUBMISSION_KEYS = (*CommandSubmission.model_fields, *SHADER_KEYS)


@dataclass
class Submission:
    """One submission folder, as the target its cases run on (its file's models made into
    the adapter's options; the grading fills in its ``error`` and options as it goes)."""

    name: str
    folder: Path
    kind: str = ""  # "command" | "shaders"; "" when the folder cannot be graded
    target: str = ""
    options: dict[str, Any] = field(default_factory=dict)
    build: str | None = None
    error: str = ""  # why it cannot be graded (every case is then an error)
    #: the limits its submission.toml asks for (the rubric caps them)
    asked_limits: dict[str, Any] = field(default_factory=dict)
    #: what its submission.toml claims about its rasterizer and features (a key it does
    #: not set: None), shown on its score sheet; the rubric decides what it is judged at
    claims: dict[str, Any] = field(default_factory=dict)


def load_submission(folder: Path) -> Submission:
    """Read ``folder/submission.toml``; never raises (a problem is the submission's
    ``error``). Neither the folder nor the file may be a link: the grader reads and copies
    them with its own rights, and would reach through a link to what it points at."""
    folder = Path(folder)
    sub = Submission(folder.name, folder)
    path = folder / SUBMISSION_FILE
    if folder.is_symlink():
        sub.error = "the submission folder is a link; expected a folder of its own"
        return sub
    if path.is_symlink():
        sub.error = f"{SUBMISSION_FILE} is a link; expected a file of its own"
        return sub
    if not path.is_file():
        sub.error = f"no {SUBMISSION_FILE} in the submission folder ({SUBMISSION_DOC})"
        return sub
    try:  # messages name the file as the student knows it, not where the grader keeps it
        sub = parse_submission(sub, read_toml(path, shown=SUBMISSION_FILE),
                               Path(SUBMISSION_FILE))
    except CaseError as exc:
        sub.error = f"malformed {SUBMISSION_FILE}: {exc}"
    return sub


def parse_submission(sub: Submission, data: dict[str, Any], path: Path) -> Submission:
    """``sub`` as its parsed file ``data`` describes it; ``path``: the file's name in
    messages. NaN and infinity are refused anywhere, and so is any claim about how the
    submission is judged (:func:`judging_claims`)."""
    problems = non_finite(data)
    problems += [(k, f"unknown key (not part of {SUBMISSION_DOC})")
                 for k in data if k not in SUBMISSION_KEYS]
    problems += judging_claims(data)
    kinds = [k for k in ("command", *SHADER_KEYS) if k in data]
    if len(kinds) != 1:
        given = ("neither is given", "", "both are given", "all three are given")[len(kinds)]
        problems.append(("", "expected one of command = \"…\", shaders = [VERT, FRAG] or "
                             f"webgl_shaders = [VERT, FRAG] ({given})"))
    if problems:
        raise CaseError(path, problems)
    if kinds[0] in SHADER_KEYS:
        return _shader_submission(sub, data, path, kinds[0])
    return _command_submission(sub, data, path)


def _validated(model: type[Strict] | type[RendererSpec], data: Mapping[str, Any],
               path: Path) -> Any:
    try:
        return model.model_validate(dict(data))
    except ValidationError as exc:
        raise CaseError(path, validation_problems(exc, "", SUBMISSION_DOC)) from None


def _shader_submission(sub: Submission, data: Mapping[str, Any], path: Path,
                       key: str = "shaders") -> Submission:
    """A shader submission (``key``: ``shaders`` for the moderngl target, ``webgl_shaders``
    for webgl): its two files, inside its folder (never through a link out)."""
    model, target = SHADER_KEYS[key]
    extra = sorted(k for k in data if k != key)
    if extra:
        raise CaseError(path, [(k, f"not used with {key} (a shader submission is graded "
                                   f"on the {target} target)") for k in extra])
    spec = _validated(model, data, path)
    files = []
    root = sub.folder.resolve()
    for i, name in enumerate(getattr(spec, key)):
        f = (sub.folder / name).resolve()
        if not f.is_relative_to(root):
            raise CaseError(path, [(f"{key}[{i}]", "expected a file inside the "
                                    f"submission folder, got {name!r}")])
        if not f.is_file():
            raise CaseError(path, [(f"{key}[{i}]", f"expected a file; {name!r} does "
                                    "not exist")])
        files.append(str(f))
    sub.kind, sub.target, sub.options = "shaders", target, {"shaders": files}
    return sub


def _command_submission(sub: Submission, data: Mapping[str, Any], path: Path) -> Submission:
    """A command submission: its renderer table as the external target's options (any
    target name that is not built in, with a command among its options, is external)."""
    try:
        from renderconf.adapters import external  # noqa: F401  (the target must load)
        from renderconf.running.renderers import parse_renderer
    except ImportError as exc:  # an installation without external renderers
        raise CaseError(path, [("command", f"command submissions need the external target, "
                                           f"which cannot be loaded here ({exc})")]) from None
    spec: CommandSubmission = _validated(CommandSubmission, data, path)
    table = {k: v for k, v in data.items() if k != "build"}
    sub.options = parse_renderer(table, file=path, key="", base_dir=sub.folder)
    sub.asked_limits = dict(data.get("limits") or {})
    claimed = data.get("capabilities") or {}
    sub.claims = {k: claimed.get(k) for k in ("subpixel_bits", "tie_rule", "features")}
    sub.kind, sub.target, sub.build = "command", COMMAND_TARGET, spec.build
    return sub


def judging_claims(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    """A problem for each thing a submission.toml says about how it is judged rather than
    what it can render (``[capabilities] judged_as``, ``informative``): the profile is the
    rubric's, and every verdict of a submission counts."""
    caps = data.get("capabilities")
    if not isinstance(caps, Mapping):
        return []
    return [(f"capabilities.{k}", "decided by the rubric, not the submission")
            for k in JUDGING_CLAIMS if k in caps]


def declined_cases(sub: Submission, cases: Sequence[Case], results: Mapping[str, Result]
                   ) -> set[str]:
    """The not-supported cases a command submission chose not to render: it does not claim
    a feature they need, or its program answered not-supported. Only a case that needs
    what its job protocol cannot carry (renderconf.adapters.external.NOT_IN_PROTOCOL for
    protocol 1: a case that checks depth alone; one that checks depth and more runs without
    the depth check) is beyond it. A shader submission chooses nothing: its target decides
    what it supports."""
    if sub.kind != "command":
        return set()
    from renderconf.adapters.external import NOT_IN_PROTOCOL
    from renderconf.model.capabilities import FEATURES, Capabilities

    beyond = set(NOT_IN_PROTOCOL) if sub.options.get("protocol", 1) < 2 else set()
    carried = Capabilities(features=frozenset(set(FEATURES) - beyond))
    return {c.id for c in cases if c.id in results
            and results[c.id].verdict == "not-supported"
            and not carried.missing(c)}


def find_submissions(folder: Path) -> list[Path]:
    """The submission folders: every sub-folder whose name does not start with ``.`` or
    ``_``, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UsageError(f"{folder}: not a folder of submissions")
    subs = sorted((p for p in folder.iterdir()
                   if p.is_dir() and not p.name.startswith((".", "_"))),
                  key=lambda p: p.name)
    if not subs:
        raise UsageError(f"{folder}: no submission folders in it (each submission is a "
                         f"folder with a {SUBMISSION_FILE})")
    clash = [p.name for p in subs if p.name == GRADEBOOK]
    if clash:
        raise UsageError(f"{folder}: a submission may not be named {GRADEBOOK}")
    return subs
