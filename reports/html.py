"""The HTML report of a run folder: ``index.html`` and one page per case.

Reads ``results.json`` and the NPY arrays each result lists (``Result.arrays``, paths
relative to the run folder) and writes, beside them:

``index.html``
    How many cases fail the run (:mod:`.standing`: informative results and failures a
    baseline expects are worded apart and not counted), in the summary and the title; the
    counts per verdict per target with each renderer's name and versions in words
    (:mod:`.describe`); each target's likely causes (``Run.findings``,
    most likely first: what is wrong, what to change, where to read, the cases each
    explains, linked, those it contradicts, and how sure it is); the case × target matrix
    of verdicts, worst first, each failing or warning cell with small reference, target
    and difference thumbnails, with a text filter (case id and title), stage and verdict
    filters; and the run's metadata.
``cases/<case>.html``
    Per target: the known mistake its frame matches (``Result.diagnosis``) with the
    reference rendered with that mistake beside the target's frame; the reference and the
    target side by side, a flip view, the difference,
    ΔE, SSIM and FLIP maps, coverage classes and errors, zoom with crisp pixels, the values
    of both images under the cursor, the checks with limits and margins, the failures and
    the log.

Every page is one self-contained file (CSS, script and images inline as ``data:`` URIs; no
network) that works from ``file://``. A case page holds each distinct image and array once
(:func:`_share_images`, :class:`PageArrays`): targets of the same precision share their
reference. All text that comes from cases and results goes
through Jinja2's autoescaping.
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
from markupsafe import Markup

from renderconf.running.results import (
    VERDICTS,
    Result,
    Run,
    array_of,
    load_array_file,
    load_run,
    safe_name,
    write_atomic,
)

from . import causes, describe, images, standing

#: Up to this many pixels (256×256) the page embeds the float values of the reference,
#: the target and the maps for the readout; above it the readout uses the PNG's 8-bit values.
FLOAT_PIXELS = 256 * 256
#: Up to this many pixels (128×128) the tolerance intervals [lo, hi] are embedded too.
INTERVAL_PIXELS = 128 * 128
#: Zoom levels (display pixels per image pixel).
ZOOMS = (0.125, 0.25, 0.5, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64)
#: The verdicts whose index cells show thumbnails (reference, target, difference).
THUMB_VERDICTS = ("fail", "error", "warn")
#: The size, in CSS pixels, a thumbnail is shown at in the index.
THUMB_SHOWN = 48
#: ΔE (CIEDE2000) shown from 0 (black) to this (brightest), clipped above.
DELTAE_RANGE = 10.0

_META_FIRST = ("time", "started", "finished", "git_commit", "git", "command", "command_line",
               "machine", "versions", "renderers", "targets")


# --- names -------------------------------------------------------------------------------


def case_filename(case_id: str) -> str:
    """The file name of a case's page inside ``cases/``: the id through the run's one
    :func:`~renderconf.running.results.safe_name` (bounded, hashed when changed), as the arrays'
    folders are named."""
    return safe_name(case_id) + ".html"


def target_anchor(target: str) -> str:
    """The fragment id of a target's section on a case page."""
    return "t-" + safe_name(target)


# --- formatting --------------------------------------------------------------------------


def fmt_num(value: Any) -> str:
    """A metric for people: integers as they are, floats to 4 significant digits."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value) or math.isinf(value):
            return str(value)
        if value == 0:
            return "0"
        if 1e-4 <= abs(value) < 1e6:
            return f"{value:.4g}" if abs(value) < 1 else f"{value:.5g}"
        return f"{value:.3e}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(fmt_num(v) for v in value) + "]"
    return str(value)


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """Nested metrics → ``[("coverage.missed_must", "12"), …]`` (the ``case`` entry, which
    holds the case's description, is left out)."""
    out: list[tuple[str, str]] = []
    for key, value in metrics.items():
        if not prefix and key == "case":
            continue
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.extend(flatten(value, name + "."))
        else:
            out.append((name, fmt_num(value)))
    return out


_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")


def visible(text: str) -> str:
    """A log for people: terminal colour codes dropped, other control characters shown as
    ``\\xNN``."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", _ANSI.sub("", text))


def paragraphs(text: str) -> list[str]:
    """Text with hard line breaks (a TOML ``why``) → paragraphs, each on one line."""
    return [" ".join(p.split()) for p in re.split(r"\n\s*\n", text.strip()) if p.strip()]


# --- reading arrays ----------------------------------------------------------------------


def _checked(arr: np.ndarray, rel: str, notes: list[str], role: str) -> np.ndarray | None:
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiub":
        notes.append(f"{role}: {rel} is not a numeric array")
        return None
    return arr


class PageLoads:
    """The arrays one page reads, each file read once: a result's arrays are one file,
    and the targets judged at the same precision share their reference's files
    (``arrays/<case>/reference-arrays/``), so a page with seven targets would otherwise
    read the same reference seven times. The arrays are read-only (they are shared
    between the page's sections); a file that cannot be read, or holds no array of the
    role, gives its note to every section that names it."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self._files: dict[str, dict[str, np.ndarray] | str] = {}

    def _file(self, rel: str) -> dict[str, np.ndarray] | str:
        """The arrays of the file at ``rel``, or why it cannot be read."""
        if rel not in self._files:
            try:
                arrays = load_array_file(self.run_dir / rel)
                for arr in arrays.values():
                    arr.flags.writeable = False
                self._files[rel] = arrays
            except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
                self._files[rel] = f"cannot read {rel} ({type(exc).__name__}: {exc})"
        return self._files[rel]

    def load(self, rel: str | None, notes: list[str], role: str) -> np.ndarray | None:
        """The array of ``role`` in the file at ``rel`` (relative to the run folder); a
        note under ``role`` in ``notes`` when it cannot be read or is not numeric."""
        if not rel:
            return None
        arrays = self._file(rel)
        if isinstance(arrays, str):
            notes.append(f"{role}: {arrays}")
            return None
        try:
            arr = array_of(arrays, role, rel)
        except ValueError as exc:
            notes.append(f"{role}: {exc}")
            return None
        return _checked(arr, rel, notes, role)


def _hw(arr: np.ndarray | None) -> tuple[int, int] | None:
    if arr is None or arr.ndim < 2:
        return None
    return int(arr.shape[0]), int(arr.shape[1])


# --- one target's section ----------------------------------------------------------------


@dataclass
class Panel:
    key: str
    title: str
    src: str
    width: int
    height: int
    caption: str = ""
    legend: list[tuple[str, str]] = field(default_factory=list)  # (colour, label)
    ramp: tuple[str, str] | None = None  # (low label, high label) under a ramp legend
    #: the key of its image on the page (:func:`_share_images`); its ``src`` is "" where an
    #: earlier panel holds the same image
    image: str = ""


@dataclass
class Section:
    result: Result
    anchor: str
    panels: list[Panel]
    notes: list[str]
    checks: list[dict[str, Any]]
    metrics: list[tuple[str, str]]
    data: dict[str, Any] | None
    width: int = 0
    height: int = 0
    flip: bool = False
    #: the known mistake the frame matches (:func:`causes.diagnosis_view`), or None
    cause: dict[str, Any] | None = None
    #: the index cell's thumbnails (:func:`_thumb_images`), made from the section's frames
    #: and stored difference for a result the index shows them for (else [])
    thumbs: list[dict[str, Any]] = field(default_factory=list)


def _default_zoom(width: int, height: int) -> float:
    """The largest zoom at which the small panels are at most 192 px (the main view, at
    twice the zoom, 384 px)."""
    fit = [z for z in ZOOMS if max(width, height) * z <= 192]
    return fit[-1] if fit else ZOOMS[0]


def _stats(arr: np.ndarray) -> str:
    finite = arr[np.isfinite(arr)]
    if finite.size == 0:
        return "no finite values"
    return f"max {fmt_num(float(finite.max()))}, mean {fmt_num(float(finite.mean()))}"


def _class_legend(labels: np.ndarray, classes: tuple[tuple[int, str, str], ...]
                  ) -> list[tuple[str, str]]:
    return [(colour, f"{name}: {int(np.count_nonzero(labels == number))}")
            for number, name, colour in classes]


@dataclass
class _Maps:
    """One result's arrays, checked against the image size ``H × W``; what does not fit
    is noted and left out."""

    arrays: dict[str, np.ndarray | None]
    notes: list[str]
    H: int
    W: int
    _checked: dict[str, np.ndarray | None] = field(default_factory=dict)

    def fits(self, role: str) -> np.ndarray | None:
        """The array of ``role`` when it is H × W, else None (noted once)."""
        if role not in self._checked:
            arr = self.arrays.get(role)
            if arr is not None and _hw(arr) != (self.H, self.W):
                self.notes.append(f"{role}: shape {arr.shape} does not match the image "
                                  f"({self.W}×{self.H})")
                arr = None
            self._checked[role] = arr
        return self._checked[role]


def _image(arrays: dict[str, np.ndarray | None], role: str, notes: list[str]
           ) -> np.ndarray | None:
    """The H×W×3 or H×W×4 frame of ``role``, or None with a note."""
    arr = arrays.get(role)
    if arr is not None and (arr.ndim != 3 or arr.shape[2] not in (3, 4)):
        notes.append(f"{role}: expected H×W×4, got shape {arr.shape}")
        return None
    return arr


def _section(loads: PageLoads, r: Result, store: PageArrays) -> Section:
    """One result's part of a case page: its checks, metrics, image panels, the data the
    page's cursor readout needs, and its index thumbnails."""
    notes: list[str] = []
    arrays = {role: loads.load(rel, notes, role) for role, rel in r.arrays.items()}
    ref, tgt = _image(arrays, "reference", notes), _image(arrays, "target", notes)
    size = _hw(ref) or _hw(tgt)
    checks = [{"name": c.name, "policy": c.policy, "value": fmt_num(c.value),
               "limit": fmt_num(c.limit), "margin": fmt_num(c.margin), "passed": c.passed,
               "reason": c.reason} for c in r.checks]
    section = Section(r, target_anchor(r.target), [], notes, checks, flatten(r.metrics),
                      None, cause=causes.diagnosis_view(r.diagnosis))
    if size is None:
        return section
    H, W = size
    section.height, section.width = H, W
    same = ref is not None and tgt is not None and _hw(tgt) == (H, W)
    if ref is not None and tgt is not None and not same:
        notes.append(f"the target is {tgt.shape[1]}×{tgt.shape[0]}, the reference "
                     f"{W}×{H}: no flip, difference or values under the cursor for it")
    maps = _Maps(arrays, notes, H, W)
    section.panels.extend(_frame_panels(r, ref, tgt, maps))
    mistaken = _mistaken_panel(arrays, section.cause, notes, maps)
    if mistaken is not None:
        section.panels.append(mistaken)
    section.flip = same
    diff = maps.fits("diff")
    if diff is None and same:
        assert ref is not None and tgt is not None
        diff = np.abs(tgt[..., :3].astype(np.float64) - ref[..., :3].astype(np.float64))
    if same and r.verdict in THUMB_VERDICTS:
        assert ref is not None and tgt is not None and diff is not None
        section.thumbs = _thumb_images(ref, tgt, diff)
    if diff is not None:
        d = images.difference(diff)
        caption = (f"|target − reference| × {fmt_num(d.scale)} (max {fmt_num(d.maximum)} "
                   "→ white)" if d.maximum > 0 else "no difference (all black)")
        section.panels.append(Panel("diff", "Difference", images.png_data_uri(d.rgb8), W, H,
                                    caption))
    section.panels.extend(_metric_panels(r, maps))
    class_panels, value_classes = _class_panels(maps)
    section.panels.extend(class_panels)
    section.data = _cursor_data(ref, tgt if same else None, value_classes, maps, store)
    return section


def _frame_panels(r: Result, ref: np.ndarray | None, tgt: np.ndarray | None, maps: _Maps
                  ) -> list[Panel]:
    """The reference and the target as images."""
    W, H = maps.W, maps.H
    alpha_note = ""
    for arr in (ref, tgt):
        if arr is not None and arr.shape[2] == 4 and not np.all(arr[..., 3] == 1):
            alpha_note = "alpha not shown (it is in the values under the cursor)"
    panels: list[Panel] = []
    if ref is not None:
        panels.append(Panel("reference", "Reference", images.png_data_uri(images.frame_rgb8(ref)),
                            W, H, alpha_note))
    if tgt is not None:
        th, tw = _hw(tgt) or (H, W)
        panels.append(Panel("target", f"Target: {r.target}",
                            images.png_data_uri(images.frame_rgb8(tgt)), tw, th, alpha_note))
    return panels


def _mistaken_panel(arrays: dict[str, np.ndarray | None], cause: dict[str, Any] | None,
                    notes: list[str], maps: _Maps) -> Panel | None:
    """The reference rendered with the mistake the frame matches (the role
    ``mistaken_reference``, docs/diagnosis.md), to set beside the target's frame."""
    if _image(arrays, "mistaken_reference", notes) is None:
        return None
    arr = maps.fits("mistaken_reference")
    if arr is None:
        return None
    caption = (f"what a renderer that makes this mistake draws: {cause['title']}" if cause
               else "what a renderer with the matched mistake draws")
    return Panel("mistaken_reference", "Reference with this mistake",
                 images.png_data_uri(images.frame_rgb8(arr)), maps.W, maps.H, caption)


def _metric_panels(r: Result, maps: _Maps) -> list[Panel]:
    """ΔE, SSIM, FLIP and the statistical test's t, as ramps."""
    W, H = maps.W, maps.H
    panels: list[Panel] = []
    deltae = maps.fits("deltae")
    if deltae is not None:
        panels.append(Panel(
            "deltae", "ΔE (CIEDE2000)",
            images.png_data_uri(images.ramp(np.asarray(deltae, np.float64) / DELTAE_RANGE)),
            W, H, f"0 → {fmt_num(DELTAE_RANGE)} (clipped); {_stats(deltae)}",
            ramp=("0", f"≥ {fmt_num(DELTAE_RANGE)}")))
    ssim = maps.fits("ssim")
    if ssim is not None:
        ssim64 = np.asarray(ssim, np.float64)
        panels.append(Panel(
            "ssim", "SSIM", images.png_data_uri(images.ramp(1.0 - ssim64)), W, H,
            f"bright = dissimilar (shows 1 − SSIM); mean SSIM {fmt_num(float(np.nanmean(ssim64)))}",
            ramp=("SSIM 1", "≤ 0")))
    flip = maps.fits("flip")
    if flip is not None:
        panels.append(Panel("flip", "FLIP", images.png_data_uri(images.ramp(flip)), W, H,
                            f"0 → 1; {_stats(np.asarray(flip, np.float64))}",
                            ramp=("0", "1")))
    t_map = maps.fits("statistical_t")
    crit = (r.metrics.get("statistical") or {}).get("critical_t")
    if t_map is not None and crit:
        panels.append(Panel(
            "statistical", "Statistical test",
            images.png_data_uri(images.ramp(np.asarray(t_map, np.float64) / (2.0 * crit))),
            W, H, f"Student's t of each pixel's excess over its allowance; the middle of the "
                  f"ramp is the critical {fmt_num(crit)}, beyond it rejected",
            ramp=("t = 0", f"≥ {fmt_num(2.0 * crit)}")))
    return panels


def _classes_panel(name: str, title: str, classes: np.ndarray, legend: Any, caption: str,
                   maps: _Maps) -> Panel:
    """A panel of per-pixel classes drawn in the colours of ``legend``."""
    return Panel(name, title, images.png_data_uri(images.classes_rgb8(classes, legend)),
                 maps.W, maps.H, caption, _class_legend(classes, legend))


def _class_panels(maps: _Maps) -> tuple[list[Panel], np.ndarray | None]:
    """Coverage classes, coverage, value and depth errors, and the reference's depth; and
    the value classes (unchecked, checked, outside) for the cursor readout."""
    H, W = maps.H, maps.W
    panels: list[Panel] = []
    coverage = maps.fits("coverage")
    if coverage is not None:
        panels.append(_classes_panel("coverage", "Coverage classes", coverage,
                                     images.COVERAGE_CLASSES, "what the reference allows", maps))
    cov_err = maps.fits("coverage_errors")
    if cov_err is not None:
        panels.append(_classes_panel("coverage_errors", "Coverage errors", cov_err,
                                     images.ERROR_CLASSES,
                                     "the target's coverage against the classes", maps))
    value_mask, value_err = maps.fits("value_mask"), maps.fits("value_errors")
    value_classes: np.ndarray | None = None
    if value_err is not None or value_mask is not None:
        checked = (np.asarray(value_mask, bool) if value_mask is not None
                   else np.ones((H, W), bool))
        outside = (np.asarray(value_err, bool) if value_err is not None
                   else np.zeros((H, W), bool))
        value_classes = np.where(outside, 2, np.where(checked, 1, 0)).astype(np.uint8)
        caption = ("values against the tolerance interval [lo, hi]" if value_err is not None
                   else "pixels whose values are checked")
        panels.append(_classes_panel("value_errors", "Value errors", value_classes,
                                     images.VALUE_CLASSES, caption, maps))
    depth_err = maps.fits("depth_errors")
    if depth_err is not None:
        depth_classes = np.where(np.asarray(depth_err, bool), 2, 1).astype(np.uint8)
        panel = _classes_panel("depth_errors", "Depth errors", depth_classes,
                               images.VALUE_CLASSES, "depth against its tolerance interval",
                               maps)
        panel.legend = _class_legend(depth_classes, images.VALUE_CLASSES[:2])
        panels.append(panel)
    ref_depth = maps.fits("reference_depth")
    if ref_depth is not None and np.ptp(np.nan_to_num(np.asarray(ref_depth, np.float64))) > 0:
        # the reference writes depth only where a draw tests it: a constant buffer is unused
        z = np.clip(np.nan_to_num(np.asarray(ref_depth, np.float64), nan=1.0), 0.0, 1.0)
        grey = np.repeat(np.floor(255.0 * z + 0.5).astype(np.uint8)[..., None], 3, axis=2)
        panels.append(Panel("reference_depth", "Reference depth", images.png_data_uri(grey),
                            W, H, "window depth, 0 (near) black to 1 (far) white; "
                                  f"{_stats(ref_depth)}"))
    return panels, value_classes


class PageArrays:
    """The arrays a case page embeds for its readout, each stored once per page: results
    whose reference (or interval, or coverage) is the same array — same precision and
    profile — share one copy, found by the hash of its bytes. Each is
    :func:`images.packed` (compressed); sections name them by key."""

    def __init__(self) -> None:
        self.entries: dict[str, dict[str, Any]] = {}

    def put(self, arr: np.ndarray, kind: str, channels: int) -> str:
        """Store ``arr`` (``kind`` "f32" or "u8", ``channels`` per pixel); returns its key."""
        a = np.ascontiguousarray(arr, dtype="<f4" if kind == "f32" else np.uint8)
        digest = hashlib.sha256(a.tobytes())
        digest.update(f"{kind}/{channels}/{a.shape}".encode())
        key = digest.hexdigest()[:16]
        if key not in self.entries:
            self.entries[key] = {"kind": kind, "channels": channels,
                                 "z": images.packed(a, kind)}
        return key


def _cursor_data(ref: np.ndarray | None, tgt: np.ndarray | None,
                 value_classes: np.ndarray | None, maps: _Maps, store: PageArrays
                 ) -> dict[str, Any]:
    """What the page's values-under-the-cursor readout needs: the keys in ``store`` of the
    frames, intervals and per-pixel maps (floats only for small images), and the class
    names."""
    W, H = maps.W, maps.H
    data: dict[str, Any] = {"w": W, "h": H, "zoom": _default_zoom(W, H), "zooms": list(ZOOMS),
                            "floats": W * H <= FLOAT_PIXELS, "arrays": {}}
    emb: dict[str, str] = data["arrays"]

    def put(name: str, arr: np.ndarray | None, kind: str, channels: int) -> None:
        if arr is None:
            return
        a = np.asarray(arr)
        if channels > 1:
            a = a[..., :channels] if a.ndim == 3 else a
            if a.ndim != 3 or a.shape[2] != channels:
                return
        elif a.ndim != 2:
            return
        emb[name] = store.put(a, kind, channels)

    ref_ch = ref.shape[2] if ref is not None else 4
    if data["floats"]:
        put("reference", ref, "f32", ref_ch)
        if tgt is not None:
            put("target", tgt, "f32", tgt.shape[2])
        if W * H <= INTERVAL_PIXELS:
            put("lo", maps.fits("lo"), "f32", ref_ch)
            put("hi", maps.fits("hi"), "f32", ref_ch)
        for name in ("deltae", "ssim", "flip"):
            put(name, maps.fits(name), "f32", 1)
    put("coverage", maps.fits("coverage"), "u8", 1)
    put("coverage_errors", maps.fits("coverage_errors"), "u8", 1)
    put("value_classes", value_classes, "u8", 1)
    data["has_target"] = tgt is not None
    data["coverage_names"] = {str(n): name for n, name, _ in images.COVERAGE_CLASSES}
    data["error_names"] = {str(n): name for n, name, _ in images.ERROR_CLASSES}
    data["value_names"] = {str(n): name for n, name, _ in images.VALUE_CLASSES}
    return data


# --- pages -------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _env() -> jinja2.Environment:
    """The one template environment of a process: jinja2 compiles a template the first
    time ``get_template`` names it and keeps it in the environment's cache, so every page
    of a report (and every report the process writes) reuses the compiled index, case
    and diff templates."""
    env = jinja2.Environment(loader=jinja2.PackageLoader("renderconf.reports", "templates"),
                             autoescape=True, trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined)
    env.filters["num"] = fmt_num
    env.filters["visible"] = visible
    env.filters["seconds"] = describe.fmt_seconds
    env.globals["verdicts"] = VERDICTS
    return env


def _static(name: str) -> Markup:
    """One of our own static files (CSS, script) to inline; never case text."""
    text = resources.files("renderconf.reports").joinpath("static", name).read_text("utf-8")
    if "</" + "script" in text.lower() or "</" + "style" in text.lower():
        raise ValueError(f"static/{name} must not contain a closing script or style tag")
    return Markup(text)


def _targets(results: Iterable[Result]) -> list[str]:
    return list(dict.fromkeys(r.target for r in results))


def _ordered_meta(meta: Mapping[str, Any]) -> list[tuple[str, Any]]:
    first = [(k, meta[k]) for k in _META_FIRST if k in meta]
    return first + [(k, v) for k, v in meta.items() if k not in _META_FIRST]


def _renderer(run: Run, target: str) -> str:
    """The target's renderer and versions in words (:func:`describe.renderer_text`) from
    the run's ``renderers`` (a name, or a mapping) or ``targets`` metadata, else from its
    first result's ``target_info``; never the raw mapping."""
    for key in ("renderers", "targets"):
        table = run.meta.get(key)
        value = table.get(target) if isinstance(table, Mapping) else None
        if isinstance(value, str) and value:
            return value
        if isinstance(value, Mapping) and describe.renderer_text(value):
            return describe.renderer_text(value)
    for r in run.results:
        if r.target == target and describe.renderer_text(r.target_info):
            return describe.renderer_text(r.target_info)
    return ""


def judged_as(run: Run, target: str) -> str:
    """How the run judged a target when not by each case's own profile, for people:
    "judged as perceptual (set by the renderer file)"; "" when by each case's."""
    table = run.meta.get("targets")
    info = table.get(target) if isinstance(table, Mapping) else None
    if not isinstance(info, Mapping) or not info.get("judged_as"):
        return ""
    by = info.get("judged_as_set_by")
    return f"judged as {info['judged_as']}" + (f" (set by {by})" if by else "")


def _target_counts(run: Run, target: str) -> dict[str, Any]:
    """One target's row of the summary: its verdicts counted over the cases that judge
    its renderer, and apart from them how many judge what its adapter emulates
    (``Result.emulated``), which are not the target's own conformance; whether its
    verdicts are informative (:func:`standing.informative_target`)."""
    c = dict.fromkeys(VERDICTS, 0)
    emulated = 0
    mine = [r for r in run.results if r.target == target]
    informative = standing.informative_target(mine)
    for r in mine:
        if r.verdict not in c:
            continue
        if r.emulated:
            emulated += 1
            continue
        c[r.verdict] += 1
    return {"target": target, "renderer": _renderer(run, target),
            "judged_as": judged_as(run, target), "counts": c, "total": sum(c.values()),
            "emulated": emulated, "informative": informative}


def _summary(run: Run) -> dict[str, int]:
    """The index's headline: how many cases fail the run (a result that gates), how many
    failing results are informative, expected by the baseline (known or flaky), and fixed."""
    keys = [standing.standing(r).key for r in run.results]
    return {"failing_cases": len(standing.failing_cases(run.results)),
            "informative": keys.count("informative"),
            "expected": keys.count("known") + keys.count("flaky"),
            "fixed": keys.count("fixed")}


def findings_anchor(target: str) -> str:
    """The fragment id of a target's likely causes on the index."""
    return "findings-" + safe_name(target)


def _case_links(case_ids: Iterable[str], target: str, present: set[str], prefix: str = ""
                ) -> list[dict[str, str | None]]:
    """Case ids as links to their pages' sections of ``target`` (None for a case without
    a page in this run)."""
    return [{"id": c, "href": f"{prefix}cases/{case_filename(c)}#{target_anchor(target)}"
             if c in present else None} for c in case_ids]


def _target_findings(run: Run, targets: list[str], present: set[str]
                     ) -> list[dict[str, Any]]:
    """Each target's likely causes for the index, most likely first (targets with none
    are left out). The fix and the reading are shown apart unless the explanation says
    them already."""
    out = []
    for t in targets:
        items = []
        for f in causes.target_findings(run.findings, t):
            items.append({**f, "explains_links": _case_links(f["explains"], t, present),
                          "contradicts_links": _case_links(f["contradicts"], t, present),
                          "show_fix": bool(f["fix"]) and f["fix"] not in f["explanation"],
                          "show_reads": bool(f["reads"]) and f["reads"] not in
                          f["explanation"]})
        if items:
            out.append({"target": t, "anchor": findings_anchor(t), "findings": items})
    return out


def write_index(run_dir: str | Path, run: Run, present: set[str] | None = None,
                thumbs: Thumbs | None = None) -> Path:
    """Write ``index.html`` of ``run`` into ``run_dir``; returns its path. ``present``: the
    cases that have a page (all of them when None); the others are listed unlinked.
    ``thumbs``: the thumbnails the case pages made (:func:`write_report`); a result not in
    it has its own made from its arrays."""
    run_dir = Path(run_dir)
    targets = _targets(run.results)
    cases: dict[str, dict[str, Result]] = {}
    for r in run.results:
        cases.setdefault(r.case_id, {})[r.target] = r
    present = set(cases) if present is None else present
    made = thumbs or {}
    rows = [_index_row(run_dir, case_id, by_target, targets, case_id in present, made)
            for case_id, by_target in cases.items()]
    rows.sort(key=lambda row: (row["order"], row["stage"], row["case_id"]))
    counts = [_target_counts(run, t) for t in targets]
    totals = {v: sum(c["counts"][v] for c in counts) for v in VERDICTS}
    html = _env().get_template("index.html.j2").render(
        rows=rows, targets=targets, counts=counts, totals=totals, summary=_summary(run),
        findings=_target_findings(run, targets, present),
        emulated=sum(c["emulated"] for c in counts),
        stages=sorted({r.stage for r in run.results}), meta=_ordered_meta(run.meta),
        css=_static("report.css"), script=_static("index.js"))
    return _write(run_dir / "index.html", html)


def _index_row(run_dir: Path, case_id: str, by_target: Mapping[str, Result],
               targets: list[str], has_page: bool, thumbs: Thumbs) -> dict[str, Any]:
    """One case's row of the matrix: a cell per target (None where it did not run) with
    its verdict, standing (:mod:`.standing`) and, for a failing or warning result, its
    thumbnails; rows sort by their worst standing."""
    first = next(iter(by_target.values()))
    page = "cases/" + case_filename(case_id) if has_page else None
    cells: list[dict[str, Any] | None] = []
    for t in targets:
        r = by_target.get(t)
        if r is None:
            cells.append(None)
            continue
        st = standing.standing(r)
        cells.append({"target": t, "verdict": r.verdict, "standing": st.key,
                      "label": st.label, "reason": r.reason, "emulated": r.emulated,
                      "href": f"{page}#{target_anchor(t)}" if page else None,
                      "cause": causes.cause_line(r.diagnosis),
                      "thumbs": _cell_thumbs(run_dir, r, thumbs)})
    return {"case_id": case_id, "title": first.title, "stage": first.stage, "href": page,
            "order": min(standing.standing(r).order for r in by_target.values()),
            "cells": cells,
            "verdicts": " ".join(sorted({r.verdict for r in by_target.values()}))}


def _cell_thumbs(run_dir: Path, r: Result, thumbs: Thumbs) -> list[dict[str, Any]]:
    """The thumbnails of a result's index cell: those its case page made, else its own;
    none for a verdict outside :data:`THUMB_VERDICTS`."""
    if r.verdict not in THUMB_VERDICTS:
        return []
    made = thumbs.get((r.case_id, r.target))
    return made if made is not None else _thumbs(run_dir, r)


def _thumbs(run_dir: Path, r: Result) -> list[dict[str, Any]]:
    """The index thumbnails of a result whose case page was not made with the index
    (:func:`_thumb_images` of its frames and stored difference); [] when its frames are
    missing or differ in size."""
    notes: list[str] = []
    loads = PageLoads(run_dir)
    ref = _image({"reference": loads.load(r.arrays.get("reference"), notes, "reference")},
                 "reference", notes)
    tgt = _image({"target": loads.load(r.arrays.get("target"), notes, "target")},
                 "target", notes)
    if ref is None or tgt is None or ref.shape[:2] != tgt.shape[:2]:
        return []
    diff = loads.load(r.arrays.get("diff"), notes, "diff")
    if diff is None or diff.shape[:2] != ref.shape[:2]:
        diff = np.abs(tgt[..., :3].astype(np.float64) - ref[..., :3].astype(np.float64))
    return _thumb_images(ref, tgt, diff)


def _thumb_images(ref: np.ndarray, tgt: np.ndarray, diff: np.ndarray
                  ) -> list[dict[str, Any]]:
    """Small reference, target and difference images of a result for its index cell
    (at most :data:`images.THUMB` pixels on a side: frames box-filtered, the difference
    ``|target − reference|`` max-pooled so that one wrong pixel still shows)."""
    small = {"reference": images.frame_rgb8(images.shrink_mean(ref[..., :3])),
             "target": images.frame_rgb8(images.shrink_mean(tgt[..., :3])),
             "difference": images.difference(images.shrink_max(diff)).rgb8}
    return [{"role": role, "src": images.png_data_uri(rgb8), "w": rgb8.shape[1],
             "h": rgb8.shape[0], **_thumb_box(rgb8.shape[1], rgb8.shape[0])}
            for role, rgb8 in small.items()]


def _thumb_box(w: int, h: int) -> dict[str, int]:
    """The displayed size of a thumbnail: scaled by a whole number (crisp pixels) or down
    to fit :data:`THUMB_SHOWN` pixels."""
    k = max(1, THUMB_SHOWN // max(w, h))
    scale = k if max(w, h) * k <= THUMB_SHOWN else THUMB_SHOWN / max(w, h)
    return {"show_w": max(1, round(w * scale)), "show_h": max(1, round(h * scale))}


def _share_images(sections: list[Section]) -> None:
    """Each distinct image once per page: the reference of targets of the same precision
    and profile is the same PNG, so the first panel keeps its ``data:`` URI and later ones
    name it by key (the page's script copies it, case.js)."""
    seen: set[str] = set()
    for s in sections:
        for p in s.panels:
            p.image = hashlib.sha256(p.src.encode("ascii")).hexdigest()[:16]
            if p.image in seen:
                p.src = ""
            seen.add(p.image)


#: The index thumbnails of the results whose case pages were written with the index, by
#: (case id, target).
Thumbs = dict[tuple[str, str], list[dict[str, Any]]]


def write_case_page(run_dir: str | Path, run: Run, case_id: str) -> Path:
    """Write ``cases/<case>.html`` for one case of ``run`` (all its targets); returns it."""
    return _write_case_page(Path(run_dir), run, case_id, {})


def _write_case_page(run_dir: Path, run: Run, case_id: str, thumbs: Thumbs) -> Path:
    """:func:`write_case_page`, keeping each section's index thumbnails in ``thumbs``."""
    results = [r for r in run.results if r.case_id == case_id]
    if not results:
        raise KeyError(f"no results for case {case_id!r}")
    by_target: dict[str, Result] = {}
    for r in results:
        by_target[r.target] = r
    results = list(by_target.values())
    info: dict[str, Any] = {}
    for r in results:
        case = r.metrics.get("case")
        if isinstance(case, Mapping):
            info = {**dict(case), **info}
    why = info.get("why")
    case_checks = info.get("checks")
    store, loads = PageArrays(), PageLoads(run_dir)
    sections = [_section(loads, r, store) for r in results]
    thumbs.update({(case_id, s.result.target): s.thumbs for s in sections})
    _share_images(sections)
    worst = min(results, key=lambda r: standing.standing(r).order)
    html = _env().get_template("case.html.j2").render(
        case_id=case_id, title=results[0].title, stage=results[0].stage,
        why=paragraphs(why) if isinstance(why, str) else [],
        case_checks=[str(c) for c in case_checks] if isinstance(case_checks, list) else [],
        requires=[str(c) for c in info.get("requires", []) or []]
        if isinstance(info.get("requires"), list) else [],
        sections=sections, worst=standing.standing(worst).label, page_arrays=store.entries,
        standings={r.target: standing.standing(r) for r in results},
        target_info={r.target: describe.info_items(r.target_info) for r in results},
        judged={r.target: judged_as(run, r.target) for r in results},
        findings_href={r.target: f"../index.html#{findings_anchor(r.target)}"
                       for r in results if causes.target_findings(run.findings, r.target)},
        css=_static("report.css"), script=_static("case.js"), ramp_css=images.ramp_css(),
        float_pixels=FLOAT_PIXELS)
    return _write(run_dir / "cases" / case_filename(case_id), html)


#: Which cases get a page: ``all``, or only those a person will look at, ``failing`` (a
#: case with a warn, fail or error result on some target; its page shows every target).
PAGES = ("all", "failing")


def page_cases(run: Run, pages: str = "all") -> list[str]:
    """The cases of ``run`` that get a page under ``pages`` (:data:`PAGES`), in run order."""
    if pages not in PAGES:
        raise ValueError(f"pages: expected one of {', '.join(PAGES)}, got {pages!r}")
    ids = dict.fromkeys(r.case_id for r in run.results)
    if pages == "failing":
        looked_at = {r.case_id for r in run.results if r.verdict in ("warn", "fail", "error")}
        ids = dict.fromkeys(c for c in ids if c in looked_at)
    return list(ids)


def write_report(run_dir: str | Path, run: Run | None = None, pages: str = "all",
                 jobs: int = 1) -> Path:
    """Write the HTML report of the run folder ``run_dir`` (``index.html`` and
    ``cases/*.html`` for the cases :func:`page_cases` picks) from ``run`` or, by default,
    from the folder (:func:`~renderconf.running.results.load_run`); returns the path of
    ``index.html``. A page of a case left out that an earlier report wrote is removed: the
    index never links a stale page. ``jobs`` above 1 writes the case pages in that many
    processes (this one among them)."""
    run_dir = Path(run_dir)
    if run is None:
        run = load_run(run_dir)
    present = page_cases(run, pages)
    thumbs = _write_case_pages(run_dir, run, present, jobs)
    keep = {case_filename(c) for c in present}
    folder = run_dir / "cases"
    if folder.is_dir():
        for old in folder.glob("*.html"):
            if old.name not in keep:
                old.unlink()
    return write_index(run_dir, run, set(present), thumbs)


#: Fewer case pages than this are written in this process whatever ``jobs`` says: a
#: worker process's start (its imports) costs about as much as this many pages.
PAGES_PER_PROCESS = 24


def _write_case_pages(run_dir: Path, run: Run, case_ids: list[str], jobs: int) -> Thumbs:
    """Write the case pages of ``case_ids``; their index thumbnails. With ``jobs`` above 1
    the cases are dealt round-robin to ``jobs`` shares (no more than one for every
    :data:`PAGES_PER_PROCESS` pages), one written here and the others in spawned
    processes, each sent the run."""
    shares = min(jobs, len(case_ids) // PAGES_PER_PROCESS)
    if shares <= 1:
        return _pages_of(run_dir, run, case_ids)
    import concurrent.futures as cf
    import multiprocessing as mp

    parts = [case_ids[i::shares] for i in range(shares)]
    from renderconf.running.processes import leave_sigint_to_parent, sigint_blocked

    # a Ctrl-C is this process's to handle: the page writers ignore it (as target workers)
    with cf.ProcessPoolExecutor(shares - 1, mp_context=mp.get_context("spawn"),
                                initializer=leave_sigint_to_parent) as pool:
        with sigint_blocked():
            futures = [pool.submit(_pages_of, run_dir, run, part) for part in parts[1:]]
        thumbs = _pages_of(run_dir, run, parts[0])
        for future in futures:
            thumbs.update(future.result())
    return thumbs


def _pages_of(run_dir: Path, run: Run, case_ids: list[str]) -> Thumbs:
    """The case pages of ``case_ids`` written; their thumbnails (a task of its own)."""
    thumbs: Thumbs = {}
    for case_id in case_ids:
        _write_case_page(run_dir, run, case_id, thumbs)
    return thumbs


def _write(path: Path, text: str) -> Path:
    """Write a page atomically, 0644 (:func:`~renderconf.running.results.write_atomic`)."""
    return write_atomic(path, lambda f: f.write(text.encode("utf-8")))
