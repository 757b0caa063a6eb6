"""The ``renderconf`` command line.

Commands: ``list`` (the case library), ``show`` (a case fully resolved, as the JSON job of
docs/design.md §6) and ``render`` (cases through a target into image files). A malformed
case or a usage mistake prints what is wrong (``file: key: expected``) on stderr and exits
with status 2, never with a traceback; a case that fails to render is reported and the
others go on (exit status 1 at the end). Set ``RENDERCONF_DEBUG=1`` to get the traceback
of a failing render instead.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table
from rich.text import Text

from renderconf.cache_options import reference_cache_folder, reference_cache_options
from renderconf.cli_errors import user_errors
from renderconf.cli_options import CLUSTER_OPTION, AliasedOption, output_option
from renderconf.errors import UsageError
from renderconf.imageio import FORMATS, write_depth, write_image
from renderconf.model.case import STAGES, Case
from renderconf.model.library import Entry, find_entries
from renderconf.progress import QUIET, VERBOSE, Progress, verbosity, verbosity_options
from renderconf.running import renderers
from renderconf.text import json_text, printable

EXIT_RENDER_FAILED = 1
#: Targets ``doctor`` starts at once.
DOCTOR_PROBES = 3


class _Group(click.Group):
    """A click group that turns the errors a user can fix into a message and exit status 2."""

    def invoke(self, ctx: click.Context) -> Any:
        with user_errors(ctx):
            return super().invoke(ctx)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="renderconf")
def cli() -> None:
    """renderconf: a conformance suite for renderers.

    A library of small declarative cases (cases/<stage>/*.toml) says what a correct
    renderer must draw; a readable reference pipeline (renderconf.reference_impl) renders
    the exact expected image for each. A CASE is a case id (raster.fill_rule.shared_diagonal),
    a glob on ids ('raster.*') or the path of a case file anywhere on disk.

    \b
    Examples:
      renderconf list --stage rasterization
      renderconf show raster.fill_rule.shared_diagonal
      renderconf render raster.fill_rule.shared_diagonal -o diagonal.png
      renderconf render --all --format npy,png -o out/reference
    """


# --- list --------------------------------------------------------------------------------


def _entry_json(entry: Entry) -> dict[str, Any]:
    from renderconf.model.capabilities import requirements

    info = entry.case.case
    return {
        "id": info.id,
        "stage": info.stage,
        "title": info.title,
        "checks": list(info.checks),
        "requires": list(info.requires),
        "needs": sorted(requirements(entry.case)),
        "tags": list(info.tags),
        "file": entry.source,
    }


#: the narrowest terminal the full table (id, stage, checks, title) is readable at
WIDE_LIST = 120


@cli.command("list")
@click.argument("patterns", nargs=-1, metavar="[PATTERN]...")
@click.option("--stage", type=click.Choice(STAGES), help="Only cases of this pipeline stage.")
@click.option("--tag", help="Only cases with this tag.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list instead of a table.")
@verbosity_options
def list_cases(patterns: tuple[str, ...], stage: str | None, tag: str | None,
               as_json: bool) -> None:
    """List the cases of the library (or those PATTERNs name): id, stage, checks, title.

    Below 120 columns each case takes two lines, its id and stage, then its title
    (shortened to the width); -v gives the whole table at any width, -q the ids alone."""
    entries = find_entries(patterns, stage=stage, tag=tag)
    if as_json:
        click.echo(json_text([_entry_json(e) for e in entries]))
        return
    if verbosity() == QUIET:
        for e in entries:
            click.echo(printable(e.id))
        return
    console = Console()
    caption = f"{len(entries)} case{'s' if len(entries) != 1 else ''}"
    if console.width >= WIDE_LIST or verbosity() == VERBOSE:
        console.print(_list_table(entries, caption))
        return
    for e in entries:
        line = Text(printable(e.id), style="bold")
        line.append(" " * max(2, console.width - len(e.id) - len(e.case.stage)))
        line.append(e.case.stage, style="dim")
        console.print(line, no_wrap=True, overflow="ellipsis")
        console.print(Text("    " + printable(e.case.case.title)), no_wrap=True,
                      overflow="ellipsis")
    console.print(f"{caption} (checks: `renderconf list -v` or --json)", highlight=False)


def _list_table(entries: list[Entry], caption: str) -> Table:
    """The full table: one row per case, long cells wrapped."""
    table = Table(caption=caption, caption_justify="left")
    table.add_column("id", no_wrap=True, style="bold")
    table.add_column("stage", no_wrap=True)
    table.add_column("checks")
    table.add_column("title")
    for e in entries:
        table.add_row(*(printable(cell, markup=True) for cell in (
            e.id, e.case.stage, ", ".join(e.case.case.checks), e.case.case.title)))
    return table


# --- show --------------------------------------------------------------------------------


def _one(pattern: str) -> Entry:
    entries = find_entries([pattern])
    if len(entries) != 1:
        ids = ", ".join(e.id for e in entries[:8]) + (", …" if len(entries) > 8 else "")
        raise UsageError(f"{pattern!r} names {len(entries)} cases ({ids}); expected one")
    return entries[0]


@cli.command()
@click.argument("case")
@verbosity_options
def show(case: str) -> None:
    """Print CASE fully resolved, as JSON: the job an external renderer gets (explicit
    matrices M, V, P beside the camera parameters, every vertex attribute, materials,
    lights, state, output size and encoding)."""
    from renderconf.model.scene import resolve, scene_to_job

    job = scene_to_job(resolve(_one(case).case))
    click.echo(json_text(job))


# --- render ------------------------------------------------------------------------------


@dataclass
class _Rendered:
    entry: Entry
    seconds: float
    files: list[Path]


CONFIG_OPTION = click.option(
    "-c", "--config", type=click.Path(dir_okay=False, path_type=Path), default=None,
    help=f"A file of [renderers.NAME] tables: external programs by name (docs/external.md) "
         f"[default: ./{renderers.DEFAULT_CONFIG} if it exists].")


def _targets(spec: str | None, config: Path | None, option: str = "--targets",
             hide: tuple[Path, ...] = (), every: bool = False,
             ) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """The targets named by the comma-separated ``spec`` and their adapter options
    (:func:`renderconf.running.renderers.resolve_targets`; ``every``: with no ``spec``,
    the opt-in targets too)."""
    names = [t.strip() for t in spec.split(",") if t.strip()] if spec else None
    return renderers.resolve_targets(names, config, hide=hide, option=option, every=every)


def _adapter(target: str, options: dict[str, Any]) -> Any:
    """``target``'s adapter (its ``render(case) -> Frame`` and its ``capabilities``), in
    this process."""
    from renderconf import adapters
    try:
        adapter = adapters.create(target, options)
    except (ImportError, AttributeError) as exc:
        raise UsageError(f"target {target!r} cannot be loaded ({exc})") from None
    ok, why = adapter.available()
    if not ok:
        raise UsageError(f"target {target!r} is not available here: {why}")
    return adapter


#: What ``render`` writes: the image formats, and the window depth as an H×W float32 array.
DEPTH_FORMAT = "depth.npy"
RENDER_FORMATS: tuple[str, ...] = (*FORMATS, DEPTH_FORMAT)


def _format_of(path: Path) -> str:
    """The render format a file name asks for: ``depth.npy`` for ``*.depth.npy``, else
    its extension."""
    if path.name.lower().endswith("." + DEPTH_FORMAT):
        return DEPTH_FORMAT
    return path.suffix.lower().lstrip(".")


def _formats(spec: str) -> list[str]:
    formats = [f.strip().lower().lstrip(".") for f in spec.split(",") if f.strip()]
    bad = [f for f in formats if f not in RENDER_FORMATS]
    if bad or not formats:
        raise UsageError(f"--format: expected one or more of {', '.join(RENDER_FORMATS)} "
                         f"(comma-separated), got {spec!r}")
    return list(dict.fromkeys(formats))


def _plan(entries: list[Entry], out: Path, format_spec: str | None) -> list[tuple[Entry,
                                                                              list[Path]]]:
    """Which files each case is written to."""
    ext = _format_of(out)
    if ext in RENDER_FORMATS and not out.is_dir():
        if len(entries) != 1:
            raise UsageError(f"{out}: one image file, but {len(entries)} cases are selected; "
                             "give a folder as -o to write one file per case")
        if format_spec is not None and _formats(format_spec) != [ext]:
            raise UsageError(f"--format {format_spec} disagrees with the extension of {out}")
        return [(entries[0], [out])]
    if ext and not out.is_dir() and len(entries) == 1:
        known = ", ".join(f".{f}" for f in FORMATS)
        raise UsageError(f"{out}: unknown image format '.{ext}'; expected one of {known} "
                         "(or a folder)")
    formats = _formats(format_spec or "npy")
    seen: dict[str, str] = {}
    for e in entries:
        if e.id in seen and seen[e.id] != e.source:
            raise UsageError(f"two selected cases share the id {e.id!r} ({seen[e.id]} and "
                             f"{e.source}); their files would overwrite each other")
        seen[e.id] = e.source
    return [(e, [out / f"{e.id}.{f}" for f in formats]) for e in entries]


def _check_frame(case: Case, frame: Any) -> Any:
    color = getattr(frame, "color", None)
    expected = (case.output.height, case.output.width, 4)
    if color is None or tuple(color.shape) != expected:
        got = None if color is None else tuple(color.shape)
        raise RuntimeError(f"the renderer returned an image of shape {got}, expected {expected}")
    return color


@dataclass
class _Outcomes:
    """What ``render`` did with each case of its plan."""

    done: list[_Rendered] = field(default_factory=list)
    failed: list[tuple[Entry, str]] = field(default_factory=list)
    unsupported: list[tuple[Entry, str]] = field(default_factory=list)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'s' if n != 1 else ''}"


def _summary(res: _Outcomes, target: str, total: float, out: Path, directory: bool) -> None:
    """Plain lines for paths (never wrapped, easy to copy), a rich table per stage. A
    one-file render is reported as that file, never as a folder."""
    if not directory:
        if res.done:
            r = res.done[0]
            click.echo(f"1 file: {r.files[0]} ({r.entry.id}, {r.seconds:.2f} s, "
                       f"target {target})")
        else:
            why = "not supported" if res.unsupported else "it failed"
            click.echo(f"0 files: {out} was not written ({why})")
        return
    table = Table(title=f"{_plural(len(res.done), 'case')} rendered with "
                        f"{printable(target, markup=True)} in {total:.2f} s",
                  title_justify="left")
    for column in ("stage", "cases", "not supported", "failed", "time"):
        table.add_column(column, justify="left" if column == "stage" else "right")
    for stage in STAGES:
        ok = [r for r in res.done if r.entry.case.stage == stage]
        counts = [sum(e.case.stage == stage for e, _ in part)
                  for part in (res.unsupported, res.failed)]
        if ok or any(counts):
            table.add_row(stage, str(len(ok)), *map(str, counts),
                          f"{sum(r.seconds for r in ok):.2f} s")
    Console().print(table)
    files = sum(len(r.files) for r in res.done)
    formats = sorted({f.suffix.lstrip(".") for r in res.done for f in r.files})
    click.echo(f"{_plural(files, 'file')} ({', '.join(formats) or 'none'}) in {out}{os.sep}")
    for part, what in ((res.unsupported, f"not supported on {target}"), (res.failed, "failed")):
        if part:
            click.echo(f"{_plural(len(part), 'case')} {what}: " + ", ".join(e.id for e, _ in part))


def _write_frame(frame: Any, entry: Entry, files: list[Path], target: str) -> None:
    """Write ``frame`` to each of ``files``, in the format its name asks for."""
    color = _check_frame(entry.case, frame)
    depth = getattr(frame, "depth", None)
    for file in files:
        if _format_of(file) == DEPTH_FORMAT:
            if depth is None:
                raise RuntimeError(f"target {target!r} returns no depth buffer")
            write_depth(file, depth)
        else:
            write_image(file, color, encoding_done=True, depth=depth)


def _render_plan(adapter: Any, target: str, plan: list[tuple[Entry, list[Path]]],
                 force: bool) -> _Outcomes:
    """Each case of ``plan`` through ``adapter``. A case the target cannot express is
    not-supported, exactly as ``run`` decides it (the target's
    :meth:`~renderconf.model.capabilities.Capabilities.why_not`, docs/design.md §4.2), and
    not rendered, unless ``force``, which renders it with a warning naming what is
    missing; an adapter that refuses the case itself (``NotSupported``) is not-supported
    too. Any other exception is that case's failure (re-raised with RENDERCONF_DEBUG)."""
    from renderconf.adapters import NotSupported

    res = _Outcomes()
    debug = os.environ.get("RENDERCONF_DEBUG", "") not in ("", "0")
    with Progress(len(plan), f"rendering ({target})", ("rendered", "not-supported", "failed"),
                  level=QUIET if len(plan) < 2 else None) as shown:
        for entry, files in plan:
            missing = adapter.capabilities.why_not(entry.case)
            if missing and not force:
                res.unsupported.append((entry, missing))
                shown.warn(f"{entry.id}: not-supported on {target}: {missing} (--force "
                           "renders it anyway)")
                shown.finished(entry.id, "not-supported", missing)
                continue
            if missing:
                shown.warn(f"warning: {entry.id}: rendered with --force, but {target} cannot "
                           f"express it: {missing}; the image is not what the case asks for")
            shown.started(entry.id)
            t0 = time.perf_counter()
            try:
                _write_frame(adapter.render(entry.case), entry, files, target)
            except UsageError:
                raise
            except NotSupported as exc:
                res.unsupported.append((entry, str(exc)))
                shown.warn(f"{entry.id}: not-supported on {target}: {exc}")
                shown.finished(entry.id, "not-supported", str(exc))
            except Exception as exc:
                if debug:
                    raise
                message = f"{type(exc).__name__}: {exc}"
                res.failed.append((entry, message))
                shown.warn(f"{entry.id}: {message}")
                shown.finished(entry.id, "failed", message)
            else:
                seconds = time.perf_counter() - t0
                res.done.append(_Rendered(entry, seconds, files))
                shown.finished(entry.id, "rendered", f"{seconds:.2f} s")
    return res


@cli.command()
@click.argument("cases", nargs=-1, metavar="[CASE]...")
@click.option("--all", "all_cases", is_flag=True, help="Every case of the library.")
@click.option("--stage", type=click.Choice(STAGES), help="Only cases of this stage.")
@click.option("--tag", help="Only cases with this tag.")
@click.option("--targets", "-t", "--target", "target", default="reference", show_default=True,
              cls=AliasedOption, hidden_aliases=("-t", "--target"), metavar="TARGET",
              help="The renderer, one: a target name (see `renderconf doctor`), a renderer "
                   "of the --config file, external:COMMAND, or module:Factory.")
@output_option("An image file (.npy, .pfm, .exr, .png, .depth.npy) for one case, else a "
               "folder.", required=True)
@click.option("-f", "--format", "format_spec", metavar="FORMATS",
              help="With a folder as -o: npy, pfm, exr, png, depth.npy, comma-separated "
                   "for several [default: npy].")
@click.option("--force", is_flag=True,
              help="Render cases the target cannot express too (a warning names what it "
                   "lacks); without it they are reported not-supported and not written.")
@CONFIG_OPTION
@verbosity_options
def render(cases: tuple[str, ...], all_cases: bool, stage: str | None, tag: str | None,
           target: str, out: Path, format_spec: str | None, force: bool,
           config: Path | None) -> None:
    """Render cases with a target into image files.

    With one case and -o ending in .npy, .pfm, .exr or .png, that one file is written; else
    -o is a folder and each case becomes <case id>.<ext> there, one file per --format.
    Files hold the frame as the case's output encoding says, row 0 at the top: .npy (H×W×4
    float32), .pfm (RGB float32, no alpha), .exr (RGBA float32, and the window depth as a Z
    channel when the target returns depth), .png (8-bit RGBA, each value clamped to [0, 1]
    and quantised to floor(255·v + 0.5), so a float32 case loses precision there);
    depth.npy is the window depth alone, an H×W float32 array. A case the target cannot
    express is not-supported, as in `run`, and not rendered (--force renders it anyway).

    Exit status: 0 when every case was rendered or not supported and at least one was
    rendered; 1 when a case failed or nothing could be rendered; 2 for bad usage.

    \b
    Examples:
      renderconf render raster.fill_rule.shared_diagonal -o diagonal.exr
      renderconf render 'raster.*' my_case.toml -o out/ --format npy,png
      renderconf render vis.depth.constant_tie -o tie.depth.npy
      renderconf render my_case.toml --targets moderngl -o my_case.png
      renderconf render --all --format npy,png -o out/reference
    """
    if all_cases and cases:
        raise UsageError("give CASE arguments or --all, not both")
    if not (cases or all_cases or stage or tag):
        raise UsageError("name at least one CASE (an id, a glob on ids or a .toml file), "
                         "or use --all, --stage or --tag")
    names, target_options = _targets(target, config)
    if len(names) != 1:
        raise UsageError(f"--targets {target}: render takes one target, got {len(names)}")
    target = names[0]
    entries = find_entries(cases, stage=stage, tag=tag)
    if not entries:
        raise UsageError("no case matches the selection")
    plan = _plan(entries, out, format_spec)
    adapter = _adapter(target, target_options.get(target, {}))
    directory = not (len(plan) == 1 and plan[0][1] == [out])
    start = time.perf_counter()
    res = _render_plan(adapter, target, plan, force)
    _summary(res, target, time.perf_counter() - start, out, directory)
    if res.failed or not res.done:
        click.get_current_context().exit(EXIT_RENDER_FAILED)


# --- run ---------------------------------------------------------------------------------




_VERDICT_STYLE = {"pass": "green", "warn": "yellow", "fail": "red", "error": "magenta",
                  "not-supported": "dim"}


def _unique_ids(entries: list[Entry]) -> list[Entry]:
    """``entries`` with one entry per case file; two files with one id are refused, naming
    both (a run names its arrays and pages by case id, so they would overwrite each
    other). One file named twice (by id and by path, say) is one case."""
    by_id: dict[str, Entry] = {}
    unique: list[Entry] = []
    for entry in entries:
        first = by_id.get(entry.id)
        if first is None:
            by_id[entry.id] = entry
            unique.append(entry)
        elif Path(first.source).resolve() != Path(entry.source).resolve():
            raise UsageError(f"two selected cases share the id {entry.id!r}: {first.source} "
                             f"and {entry.source}; a run needs each id once")
    return unique


@cli.command()
@click.argument("cases", nargs=-1, metavar="[CASE]...")
@click.option("--targets", "targets_spec", metavar="A,B",
              help="Targets to run, comma-separated [default: every target available "
                   "here, but for the opt-in ones that take seconds a case (doctor marks "
                   "them)].")
@click.option("--stage", type=click.Choice(STAGES), help="Only cases of this stage.")
@click.option("--tag", help="Only cases with this tag.")
@click.option("-o", "--output", "out", default=Path("out/report"), show_default=True,
              type=click.Path(path_type=Path), help="The report folder.")
@click.option("-j", "--jobs", default=1, show_default=True, type=click.IntRange(1, 64),
              help="Cases run at once: more than 1 runs them in that many worker "
                   "processes, each with its own target processes.")
@CLUSTER_OPTION
@click.option("--timeout", "timeout_s", default=120.0, show_default=True,
              type=click.FloatRange(min=0.1), help="Seconds a target may take for one case.")
@click.option("--shaders", nargs=2, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              metavar="VERT FRAG", default=None,
              help="Grade your own GLSL vertex and fragment shaders on the moderngl target "
                   "(interface: docs/shaders.md).")
@click.option("--webgl-shaders", nargs=2,
              type=click.Path(exists=True, dir_okay=False, path_type=Path),
              metavar="VERT FRAG", default=None,
              help="Grade your own GLSL ES 3.00 (WebGL 2) vertex and fragment shaders on the "
                   "webgl target (interface: docs/shaders.md).")
@click.option("--diagnose/--no-diagnose", default=True, show_default=True,
              help="After the cases, name the known mistakes that the failing targets' "
                   "frames match (docs/diagnosis.md).")
@click.option("--baseline", "baseline_path", type=click.Path(path_type=Path), metavar="FILE",
              help="Expected outcomes (a baseline TOML file, or a previous run's folder or "
                   "results.json): known fails and flakes do not fail the run, new ones "
                   "do (docs/baselines.md).")
@click.option("--fail-on-fixed", is_flag=True,
              help="With --baseline, also fail when an expected failure passes (to keep "
                   "the baseline current).")
@click.option("--pages", type=click.Choice(["all", "failing"]), default="all",
              show_default=True,
              help="Which cases get a page in the report: all, or those that did not pass "
                   "(the others are listed in the index, unlinked).")
@reference_cache_options("none: the references are kept in memory for this run")
@CONFIG_OPTION
@verbosity_options
def run(cases: tuple[str, ...], targets_spec: str | None, stage: str | None, tag: str | None,
        out: Path, jobs: int, cluster: str | None, timeout_s: float,
        shaders: tuple[Path, Path] | None, webgl_shaders: tuple[Path, Path] | None,
        diagnose: bool, baseline_path: Path | None,
        fail_on_fixed: bool, pages: str, reference_cache: Path | None,
        no_reference_cache: bool, config: Path | None) -> None:
    """Render cases on targets, compare each with the reference, write the report.

    Every selected case (all of them when none is named) runs on every target; each frame
    is compared with the reference rendered for that target's declared precision, and the
    case's policy gives the verdict: pass, warn, fail, not-supported or error. Results are
    written as each case finishes, so an interrupted run keeps what it did. The folder gets
    results.json, junit.xml and index.html with one page per case. It must be new, empty or
    one a run wrote before (marked by its .renderconf-run file), and a run holds it: a
    second run into the same folder is refused.

    Exit status: 0 when every supported case passes (warnings included), 1 when anything
    fails or errors, 2 for bad usage or a malformed case. With --baseline, 1 only for
    fails and errors the baseline does not expect (and fixed ones with --fail-on-fixed).

    \b
    Examples:
      renderconf run
      renderconf run 'raster.*' --targets reference -o out/raster
      renderconf run --stage shading --jobs 2
      renderconf run --cluster local:2
      renderconf run --cluster tcp://scheduler:8786 -o /shared/report
      renderconf run 'shade.*' --shaders my.vert my.frag
      renderconf run 'shade.*' --webgl-shaders my_es.vert my_es.frag
      renderconf run --targets 'external:./myrenderer {job}'
      renderconf run --config renderers.toml --targets minirast
    """
    from renderconf.running import baseline as expected
    from renderconf.running import runner

    the_baseline = expected.load_baseline(baseline_path) if baseline_path else None
    if (shaders or webgl_shaders) and targets_spec is None:
        targets_spec = ",".join(t for t, given in (("moderngl", shaders),
                                                   ("webgl", webgl_shaders)) if given)
    store = reference_cache_folder(reference_cache, no_reference_cache, None)
    targets, target_options = _targets(targets_spec, config,
                                       hide=(out,) if store is None else (out, store))
    store = _store_if_hidden(store, targets, target_options)
    if shaders:
        if "moderngl" not in targets:
            raise UsageError("--shaders grades shaders on the moderngl target; add it to "
                             "--targets")
        target_options["moderngl"] = {"shaders": [str(p.resolve()) for p in shaders]}
    if webgl_shaders:
        if "webgl" not in targets:
            raise UsageError("--webgl-shaders grades shaders on the webgl target; add it to "
                             "--targets")
        target_options["webgl"] = {"shaders": [str(p.resolve()) for p in webgl_shaders]}
    entries = find_entries(cases, stage=stage, tag=tag) if (cases or stage or tag) \
        else find_entries(["*"])
    if not entries:
        raise UsageError("no case matches the selection")
    entries = _unique_ids(entries)
    # the folder is held until the report is written: a second run into it is refused
    with runner.RunFolder(out) as folder:
        options = runner.RunOptions(targets=targets, out=out, jobs=jobs, timeout_s=timeout_s,
                                    only_available=targets_spec is None,
                                    target_options=target_options, folder=folder,
                                    diagnose=diagnose, cluster=cluster,
                                    reference_store=store)
        the_run, interrupted = _run_shown([e.case for e in entries], options)
        against = expected.apply_and_save(the_run, the_baseline, out / "results.json") \
            if the_baseline else None
        _write_reports(out, the_run, pages, jobs)
    for name, why in the_run.meta.get("unavailable_targets", {}).items():
        click.echo(printable(f"skipped target {name}: not available here ({why})"), err=True)
    _run_summary(the_run, [t for t in targets if t not in
                           the_run.meta.get("unavailable_targets", {})], out)
    if interrupted:
        click.echo("interrupted: the report holds the cases that finished", err=True)
        click.get_current_context().exit(130)
    if not the_run.results:
        click.echo("no result: no target could run a case", err=True)
        click.get_current_context().exit(EXIT_RENDER_FAILED)
    bad = [r for r in the_run.results if r.gates]
    if against:
        _baseline_summary(against, str(baseline_path))
        bad = against.gating(fail_on_fixed)
    click.get_current_context().exit(EXIT_RENDER_FAILED if bad else 0)


def _baseline_summary(against: Any, path: str) -> None:
    """The run against its baseline: counts, new and fixed results; stale entries warned."""
    from renderconf.running import baseline as expected

    for line in expected.summary_lines(against, path):
        click.echo(printable(line))
    for line in expected.stale_lines(against, path):
        click.echo(printable(line), err=True)


def _store_if_hidden(store: Path | None, targets: list[str],
                     target_options: dict[str, dict[str, Any]]) -> Path | None:
    """``store``, unless a target is an external program and the box cannot hide the
    store from it (:func:`renderconf.running.sandbox.hides_folders`): the program could
    read the expected frames there, or plant frames later runs would be judged against.
    Said on stderr when it is left unused."""
    from renderconf.running import distribute, sandbox

    programs = [t for t in targets
                if "sandbox" in distribute.resources_for(t, target_options.get(t))]
    if store is None or not programs or sandbox.hides_folders():
        return store
    click.echo(printable(f"--reference-cache {store}: not used: {programs[0]} is a program "
                         "and the box here cannot hide the folder from it (no bubblewrap); "
                         "the references are kept in memory"), err=True)
    return None


def _run_shown(cases: list[Case], options: Any) -> tuple[Any, bool]:
    """:func:`renderconf.running.runner.run` with its progress shown (the running cases on
    a terminal, a line per result elsewhere: :mod:`renderconf.progress`); the run, and
    whether it was interrupted (the run is then what it finished: results.json, or what
    the journal recorded if the run stopped before writing it)."""
    from renderconf.running import runner
    from renderconf.running.results import VERDICTS, Result, load_run

    with Progress(len(cases) * len(options.targets), "running", VERDICTS) as shown:

        def step(result: Result) -> None:
            # an informative target's fails do not gate the run: counted apart
            apart = result.informative and result.verdict in ("warn", "fail", "error")
            shown.finished(f"{result.case_id} @ {result.target}",
                           f"{result.verdict} (informative)" if apart else result.verdict,
                           result.reason)

        options.started = lambda case_id, target: shown.started(f"{case_id} @ {target}")
        options.ready = lambda targets: shown.set_total(len(cases) * len(targets))
        options.diagnosis_progress = lambda done, total, what: shown.phase(
            "diagnosing", done, total, what)
        try:
            return runner.run(cases, options, progress=step), False
        except KeyboardInterrupt:
            return load_run(options.out), True


def _write_reports(out: Path, the_run: Any, pages: str = "all", jobs: int = 1) -> None:
    """index.html with its case pages (those ``pages`` picks, written by ``jobs``
    processes) and junit.xml, of the run just made (the one results.json holds)."""
    try:
        from renderconf import reports
    except ImportError:  # the report writers are an optional part of the package
        return
    reports.write_all(out, pages, the_run, jobs)


def _run_summary(the_run: Any, targets: list[str], out: Path) -> None:
    from renderconf.running.results import VERDICTS, failing_cases, informative_target

    table = Table(title=f"{len({r.case_id for r in the_run.results})} cases × "
                        f"{len(targets)} target{'s' if len(targets) != 1 else ''}",
                  title_justify="left")
    table.add_column("target")
    for v in VERDICTS:
        table.add_column(v, justify="right", style=_VERDICT_STYLE[v])
    for t in targets:
        mine = [r for r in the_run.results if r.target == t]
        name = t + (" (informative)" if informative_target(mine) else "")
        table.add_row(printable(name, markup=True),
                      *[str(sum(r.verdict == v for r in mine)) for v in VERDICTS])
    Console().print(table)
    # what fails the run first, then the failures that do not count (Result.gates)
    bad = sorted((r for r in the_run.results if r.verdict in ("fail", "error")),
                 key=lambda r: not r.gates)
    for r in bad[:20]:
        note = "" if r.gates else " (informative)" if r.informative else \
            f" ({r.baseline}: expected by the baseline)"
        click.echo(printable(f"{r.verdict.upper():5} {r.case_id} @ {r.target}{note}: "
                             f"{r.reason}"))
    if len(bad) > 20:
        click.echo(f"... and {len(bad) - 20} more (see the report)")
    failing = failing_cases(the_run.results)
    head = ("1 case fails the run" if len(failing) == 1 else
            f"{len(failing)} cases fail the run") if failing else "no result fails the run"
    apart = sum(not r.gates for r in bad)
    click.echo(head + (f"; {apart} failure{'s' if apart != 1 else ''} that do not count "
                       "(informative targets, expected by the baseline)" if apart else ""))
    _findings_summary(the_run)
    index = out / "index.html"
    click.echo(f"report: {index if index.exists() else out / 'results.json'}")


def _findings_summary(the_run: Any, top: int = 3) -> None:
    """The likely causes of each target's failures, the first ``top`` per target
    (docs/diagnosis.md), and why diagnosis has none when it failed."""
    if the_run.meta.get("diagnosis_error"):
        click.echo(printable(f"diagnosis: {the_run.meta['diagnosis_error']}"), err=True)
    console = Console()
    for target in dict.fromkeys(f["target"] for f in the_run.findings):
        mine = [f for f in the_run.findings if f["target"] == target][:top]
        console.print(f"[bold]likely causes @ {printable(target, markup=True)}[/bold]")
        for f in mine:
            console.print(printable(
                f"  {f['rank']}. {f['title']} — explains {len(f['explains'])} case"
                f"{'s' if len(f['explains']) != 1 else ''}"
                + (f", contradicts {len(f['contradicts'])}" if f["contradicts"] else "")
                + f" (confidence {f['confidence']:.2f}; {f['mistake']})", markup=True),
                highlight=False, soft_wrap=True)


# --- compare -----------------------------------------------------------------------------


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = value


@cli.command("compare")
@click.argument("first", type=click.Path(path_type=Path))
@click.argument("second", type=click.Path(path_type=Path))
@click.option("--encoding", type=click.Choice(["srgb", "linear", "gamma"]), default="srgb",
              show_default=True, help="How both images' values are encoded.")
@click.option("--gamma", default=2.2, show_default=True, type=click.FloatRange(min=0.01),
              help="The exponent, with --encoding gamma.")
@output_option("A folder for the maps: diff, ΔE, SSIM and FLIP as PNG and NPY.",
               old=("--out",))
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON.")
@verbosity_options
def compare_command(first: Path, second: Path, encoding: str, gamma: float, out: Path | None,
                    as_json: bool) -> None:
    """Compare two image files (PNG, EXR, PFM or NPY), the first as the reference.

    Prints every metric — absolute differences (as stored and in linear light), SSIM,
    CIEDE2000 ΔE (mean, p95, max) and FLIP (mean, p99) — and with -o writes their maps.
    Perceptual metrics see both images as displayed: decoded, clipped to [0, 1] and
    encoded as sRGB.

    \b
    Examples:
      renderconf compare reference.png mine.png
      renderconf compare a.exr b.exr --encoding linear -o maps/ --json
    """
    from renderconf.imageio import read_image
    from renderconf.judge import compare as judge

    a, b = read_image(first), read_image(second)
    try:
        result = judge.compare_images(a, b, encoding, gamma)
    except ValueError as exc:
        raise UsageError(f"{first} vs {second}: {exc}") from None
    if out is not None:
        _write_maps(out, result.maps)
    if as_json:
        click.echo(json.dumps(result.metrics, indent=2))
        return
    flat: dict[str, Any] = {}
    _flatten("", result.metrics, flat)
    table = Table(title=printable(f"{first} vs {second} ({a.shape[1]}×{a.shape[0]}, "
                                  f"{encoding})", markup=True),
                  title_justify="left")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, value in flat.items():
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        table.add_row(key, shown)
    Console().print(table)
    if out is not None:
        click.echo(f"maps in {out}{os.sep}")


def _write_maps(out: Path, maps: dict[str, Any]) -> None:
    import numpy as np

    from renderconf.reports import images

    out.mkdir(parents=True, exist_ok=True)
    shown = {
        "diff": lambda m: images.difference(m).rgb8,
        "deltae": lambda m: images.ramp(m / 10.0),  # ΔE 0..10
        "ssim": lambda m: images.ramp(1.0 - m),  # dissimilarity
        "flip": images.ramp,
    }
    for name, array in maps.items():
        if array is None:
            continue
        np.save(out / f"{name}.npy", array)
        if name in shown:
            write_image(out / f"{name}.png", shown[name](np.asarray(array)) / 255.0)


# --- doctor ------------------------------------------------------------------------------


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
@CONFIG_OPTION
@verbosity_options
def doctor(as_json: bool, config: Path | None) -> None:
    """Say which targets work on this machine, and why not where they do not.

    Each target is started in a process of its own, as a run would start it, and asked
    whether it is available; its versions and renderer strings are listed. Targets are
    probed a few at a time (a start mostly waits: for a browser, a GL context, LLVM) and
    listed in their order. Each is shown on stderr as it is probed (a line per target
    where stderr is not a terminal).
    """
    names, options = _targets(None, config, every=True)
    starting: set[Any] = set()  # the probes' target processes now starting

    with Progress(len(names), "probing targets", ("available", "unavailable")) as shown:

        def probe(name: str) -> dict[str, Any]:
            shown.started(name)
            row = _probe(name, options.get(name), starting)
            shown.finished(name, "available" if row["available"] else "unavailable",
                           row["why"], shown_as=f"{name}: {row['why']}")
            return row

        rows = _probed(names, probe, starting)
    rows.append(_external_row())
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    table = Table(title="targets on this machine", title_justify="left")
    for col in ("target", "available", "renderer / versions", "precision"):
        table.add_column(col)
    for r in rows:
        info = "\n".join(f"{k}: {v}" for k, v in r["info"].items()) or r["why"]
        prec = (f"{r['subpixel_bits'] if r['subpixel_bits'] is not None else 'float'} "
                f"subpixel bits, ties {r['tie_rule'] or 'unknown'}, {r['output']} output"
                + (", stochastic" if r["stochastic"] else ""))
        opt_in = " (opt-in: run when named)" if r["opt_in"] else ""
        table.add_row(printable(r["target"], markup=True) + opt_in,
                      "[green]yes[/]" if r["available"] else "[red]no[/]",
                      printable(info if r["available"] else r["why"], markup=True),
                      prec if r["output"] else "as the program declares")
    Console().print(table)


def _probed(names: list[str], probe: Any, starting: set[Any]) -> list[dict[str, Any]]:
    """``probe(name)`` of each of ``names``, :data:`DOCTOR_PROBES` at a time, in their
    order. A Ctrl-C cancels those not started and kills the target processes in
    ``starting`` (their starts then end at once), then propagates."""
    pool = cf.ThreadPoolExecutor(DOCTOR_PROBES, thread_name_prefix="doctor")
    futures = [pool.submit(probe, name) for name in names]
    try:
        while cf.wait(futures, timeout=0.25).not_done:  # short waits: a Ctrl-C gets in
            pass
        rows = [f.result() for f in futures]
    except KeyboardInterrupt:
        pool.shutdown(wait=False, cancel_futures=True)
        while not all(f.done() for f in futures):
            for proc in list(starting):
                proc.abort()
            cf.wait(futures, timeout=0.2)
        raise
    pool.shutdown()
    return rows


def _probe(name: str, options: dict[str, Any] | None,
           starting: set[Any] | None = None) -> dict[str, Any]:
    """Start target ``name`` in a process of its own, as a run would, and say what it
    answers: available or why not, its versions, precision and output. The process is in
    ``starting`` while it starts (for a Ctrl-C to stop it)."""
    from renderconf import adapters
    from renderconf.running.runner import TargetProcess

    proc = TargetProcess(name, timeout_s=120, options=options)
    if starting is not None:
        starting.add(proc)
    try:
        proc.ensure()
    finally:
        if starting is not None:
            starting.discard(proc)
        proc.close()
    caps = proc.capabilities
    return {
        "target": name, "available": proc.available, "why": proc.why, "info": proc.info,
        "opt_in": name in adapters.OPT_IN,
        **(dict.fromkeys(("subpixel_bits", "tie_rule")) if caps is None
           else caps.precision.as_dict()),
        "output": None if caps is None else caps.output,
        "stochastic": None if caps is None else caps.stochastic,
        "features": None if caps is None else len(caps.features),
    }


def _external_row() -> dict[str, Any]:
    """Any program through the job protocol: the sandbox it runs in here, weaker
    mechanisms named (docs/security.md)."""
    from renderconf.running import sandbox
    iso = sandbox.isolation()
    return {"target": "external:COMMAND", "available": True,
            "why": "any program, through the job protocol (docs/external.md)",
            "info": {"isolation": f"{iso.kind} ({iso.description})"}, "opt_in": False,
            "subpixel_bits": None, "tie_rule": None, "output": None, "stochastic": None,
            "features": None}


# --- grade -------------------------------------------------------------------------------

from renderconf.grade_cli import grade_command  # noqa: E402  (the command lives with grading)

cli.add_command(grade_command, "grade")
from renderconf.diff_cli import baseline_command, diff_command  # noqa: E402

cli.add_command(diff_command, "diff")
cli.add_command(baseline_command, "baseline")


def main() -> None:
    """The ``renderconf`` console script."""
    cli(prog_name="renderconf")


if __name__ == "__main__":
    main()
