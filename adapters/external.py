"""Any program, in any language, as a target: the job protocol of docs/external.md.

For each case the adapter writes the fully resolved scene as ``job.json`` (schema
``renderconf/schema/job-N.json`` for the renderer's ``protocol`` N, 1 or 2) into a fresh
directory, runs the program there under
:mod:`renderconf.running.sandbox` (limits, a scrubbed environment, no network, the run's outputs
and hidden cases out of sight), and reads back the image it wrote:

* exit status 0 and ``output.path`` written — the frame (PFM or EXR for float cases, PNG
  for 8-bit ones), checked for size, channels and range before the judge sees it; with
  protocol 2 and ``depth-readback`` claimed, also the depth buffer ``output.depth`` names
  (a one-channel PFM, or the ``Z`` channel of the EXR), checked for size, finiteness and
  range [0, 1];
* exit status 77 — ``not-supported``, with the reason the program printed
  (``not-supported: REASON`` on stderr);
* anything else — an ``error``: ``timeout``, ``crash`` (with the stderr tail), ``no
  output``, ``bad output``.

The program is never trusted: the adapter only reads the files it asked for.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported, RenderError
from renderconf.errors import ImageError
from renderconf.imageio import ImageMissing, read_untrusted, read_untrusted_depth
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.scene import JOB_FILE_FORMATS, resolve, scene_to_job
from renderconf.running import sandbox
from renderconf.running.renderers import Claims, parse_renderer
from renderconf.running.sandbox import SAFE_PATH, Completed, Limits, isolation

#: The exit status that says "this job needs something I cannot do".
NOT_SUPPORTED_STATUS = 77
#: Features a program cannot deliver through protocol version 1 (it returns colour only).
NOT_IN_PROTOCOL = {"depth-readback": "job protocol 1 returns colour only, no depth"}
#: How far below 0 a colour value may be (float rounding in a subtraction) before the
#: output counts as out of range.
RANGE_SLACK = 2.0**-20
_MEMORY_WORDS = re.compile(r"MemoryError|out of memory|cannot allocate|bad_alloc|"
                           r"memory allocation", re.IGNORECASE)
_FILE_SIZE_WORDS = re.compile(r"File too large|EFBIG", re.IGNORECASE)
_DISK_FULL_WORDS = re.compile(r"No space left on device|ENOSPC", re.IGNORECASE)
_SIGNAL_HINTS = {"SIGXCPU": "its CPU-time limit", "SIGXFSZ": "its output-size limit",
                 "SIGKILL": "out of memory, or past a limit"}


class ExternalAdapter:
    """A program that reads a job file and writes an image."""

    def __init__(self, command: str, name: str = "external",
                 base_dir: str | Path | None = None,
                 capabilities: Mapping[str, Any] | None = None,
                 limits: Mapping[str, Any] | None = None,
                 env: Mapping[str, str] | None = None,
                 float_format: str = "pfm", protocol: int = 1,
                 hide: Sequence[str | Path] = (), confine: bool = False) -> None:
        spec = parse_renderer({"command": command,
                               "capabilities": dict(capabilities or {}),
                               "limits": dict(limits or {}), "env": dict(env or {}),
                               "float_format": float_format, "protocol": protocol},
                              key=name, base_dir=base_dir)
        self.name = name
        self.command = command
        self.base_dir = Path(spec["base_dir"] or Path.cwd())
        self.limits = Limits(**spec["limits"])
        self.env = spec["env"]
        self.formats = {**JOB_FILE_FORMATS, "float32": spec["float_format"]}
        self.hide = [Path(p).resolve() for p in hide]
        #: only its folder and the system's are visible to it (a graded submission: paths
        #: its command names elsewhere are not bound)
        self.confine = confine
        #: the job protocol's version it speaks (docs/external.md)
        self.protocol: int = spec["protocol"]
        claims = spec["capabilities"]
        features = set(claims["features"])
        beyond = NOT_IN_PROTOCOL if self.protocol == 1 else {}
        #: it writes the depth buffer (protocol 2 only: the description refuses it before)
        self.reads_depth = "depth-readback" in features
        self.capabilities = Capabilities(
            features=frozenset(features - set(beyond)),
            precision=Claims.model_validate(claims).precision, output="float32",
            judged_as=claims["judged_as"], informative=claims["informative"],
            reasons={**beyond,
                     **{f: "the renderer does not claim it" for f in FEATURES
                        if f not in features and f not in beyond}})
        self._argv = self._resolve(shlex.split(command))

    # -- the command ---------------------------------------------------------------------

    def _resolve(self, argv: list[str]) -> list[str]:
        """The program found on the box's PATH (:data:`SAFE_PATH`) or against ``base_dir``;
        relative arguments naming files in ``base_dir`` made absolute (the program runs
        elsewhere)."""
        if not argv:
            return argv
        out = []
        for i, arg in enumerate(argv):
            if "{" in arg or arg.startswith("-"):
                out.append(arg)
                continue
            local = self.base_dir / arg
            try:
                local.exists()
            except OSError:  # a name too long for a file: an argument, not a path
                out.append(arg)
                continue
            if i == 0 and "/" not in arg:
                found = shutil.which(arg, path=SAFE_PATH) or (str(local) if local.is_file()
                                                              else None)
                out.append(found or arg)
            elif not Path(arg).is_absolute() and local.exists():
                out.append(str(local.resolve()))
            else:
                out.append(arg)
        return out

    def _own_files(self) -> list[Path]:
        """What the program needs to see wherever it lies (the box shows only system
        folders besides): the renderer's folder, the program, the prefix it is installed
        in when it sits in ``PREFIX/bin`` (its ``lib`` and ``share``; a Python venv's
        ``pyvenv.cfg`` and packages), and every absolute path among its arguments (a
        script, a scene library; the sandbox keeps those that exist). Confined: the
        renderer's folder alone."""
        if self.confine:
            return [self.base_dir]
        program = Path(self._argv[0])
        files = [self.base_dir, program]
        if program.parent.name == "bin":
            files.append(program.parent.parent)
        files += [Path(a) for a in self._argv[1:] if "{" not in a and Path(a).is_absolute()]
        return files

    def _argv_for(self, job: Path, output: Path) -> list[str]:
        argv = [a.replace("{job}", str(job)).replace("{output}", str(output))
                for a in self._argv]
        if not any("{job}" in a for a in self._argv):
            argv.append(str(job))
        return argv

    # -- the adapter protocol ------------------------------------------------------------

    def available(self) -> tuple[bool, str]:
        if not self._argv:
            return False, "empty command"
        program = Path(self._argv[0])
        if not program.is_absolute():
            return False, f"program {self._argv[0]!r} not found (on PATH or in {self.base_dir})"
        if not program.is_file():
            return False, f"program {program} does not exist (build it first?)"
        if not program.stat().st_mode & 0o111:
            return False, f"program {program} is not executable"
        # the renderer's folder may hold more than its own (a checkout): what is not its own
        # is left out without a word; the files it names must be visible
        visible = self._own_files() if self.confine else \
            [p for p in self._own_files()[1:] if p.exists()]
        if self.confine and not (sandbox.in_system(program)
                                 or program.resolve().is_relative_to(self.base_dir.resolve())):
            return False, (f"program {program} is outside the submission's folder and the "
                           "system's folders, so the box does not show it")
        for path in visible:
            problem = sandbox.visibility_problem(path)
            if problem:
                return False, problem
        return True, f"runs {shlex.join(self._argv)}; isolation: {isolation().kind}"

    def info(self) -> dict[str, str]:
        iso = isolation()
        lim = self.limits
        return {"renderer": f"external: {self.command}", "program": self._argv[0],
                "isolation": f"{iso.kind} ({iso.description})",
                "limits": f"wall {lim.wall_s:g} s, CPU {lim.cpu_seconds:g} s, "
                          f"memory {lim.memory_mb} MiB, output {lim.output_mb} MiB, "
                          f"processes {lim.processes}"}

    def render(self, case: Case) -> Frame:
        file_format = self.formats[case.output.format]
        with sandbox.job_dir(self.limits) as workdir:
            output = workdir / f"output.{file_format}"
            job = workdir / "job.json"
            data = scene_to_job(resolve(case), output.name, file_format, self.protocol)
            job.write_text(json.dumps(data), encoding="utf-8")
            done = sandbox.run(self._argv_for(job, output), workdir, self.limits,
                               hide=self.hide, env=self.env, readable=self._own_files())
            self._check_exit(done)
            try:
                color = self._read(output, file_format, case)
                depth = self._read_depth(workdir, data["output"]["depth"], case) \
                    if self.reads_depth else None
            except RenderError as exc:  # what it printed may say why its image is wrong
                raise RenderError(str(exc), _log(done)) from None
        return Frame(color=color, depth=depth, encoding=case.output.encoding,
                     meta={"program_seconds": round(done.seconds, 3)})

    def close(self) -> None:
        pass

    # -- reading what it did -------------------------------------------------------------

    def _check_exit(self, done: Completed) -> None:
        log = _log(done)
        if done.timed_out:
            raise RenderError(f"timeout: the program ran past its wall-time limit of "
                              f"{self.limits.wall_s:g} s", log)
        if done.returncode == NOT_SUPPORTED_STATUS:
            lines = [ln.strip() for ln in done.stderr.splitlines() if ln.strip()]
            said = next((ln.split(":", 1)[1].strip() for ln in lines
                         if ln.lower().startswith("not-supported:")), None)
            raise NotSupported(said or "the program said not-supported (exit status 77)")
        if done.returncode != 0:
            sig = done.signal
            if sig is not None:
                hint = _SIGNAL_HINTS.get(sig)
                what = f"was killed by {sig}" + (f": {hint}" if hint else "")
            else:
                what = f"exited with status {done.returncode}"
            if done.out_of_memory or _MEMORY_WORDS.search(done.stderr):
                what += f" (out of memory: its limit is {self.limits.memory_mb} MiB" + \
                    (" for all its processes together)" if done.out_of_memory else ")")
            elif done.process_limit_hit:
                what += f" (it reached its limit of {self.limits.processes} processes)"
            elif _FILE_SIZE_WORDS.search(done.stderr):
                what += f" (a file past its output-size limit of {self.limits.output_mb} MiB)"
            elif _DISK_FULL_WORDS.search(done.stderr):
                what += (f" (its files past its output-size limit of {self.limits.output_mb} "
                         "MiB in all)")
            raise RenderError(f"crash: the program {what}", log)

    def _read(self, output: Path, file_format: str, case: Case) -> np.ndarray:
        """The image the program wrote, read without trusting it: not through a link, a
        regular file of at most ``output_mb``, its header of the case's size and 3 or 4
        channels before anything is decoded (renderconf.imageio.read_untrusted)."""
        # protocol 2 may carry depth as a Z channel beside R, G, B, A
        channels = (3, 4, 5) if file_format == "exr" and self.protocol >= 2 else (3, 4)
        try:
            color = read_untrusted(output, width=case.output.width, height=case.output.height,
                                   max_bytes=self.limits.output_mb * 1024 * 1024,
                                   file_format=file_format, channels=channels)
        except ImageMissing:
            raise RenderError(f"no output: the program exited 0 without writing "
                              f"{output.name} ({file_format.upper()})") from None
        except ImageError as exc:
            prefix = "" if exc.what.startswith("wrong size") else "bad output: "
            raise RenderError(f"{prefix}{exc.what}") from None
        finite = np.isfinite(color)
        low = finite & (color < -RANGE_SLACK)
        if low.any():
            y, x, c = (int(v) for v in np.argwhere(low)[0])
            raise RenderError(f"bad output: negative colour values ({int(low.sum())} "
                              f"values; first {float(color[y, x, c]):.6g} at pixel "
                              f"(x={x}, y={y}), channel {'RGBA'[c]})")
        return color

    def _read_depth(self, workdir: Path, depth: Mapping[str, str], case: Case) -> np.ndarray:
        """The depth buffer the program wrote where the job's ``output.depth`` says (a
        one-channel PFM, or the Z channel of the EXR), read as :meth:`_read` reads the
        image; every value finite and within [0, 1] (window depth as stored, docs/external.md
        §7), or the case is an error naming the file."""
        path = workdir / depth["path"]
        fmt = depth["file_format"]
        what = f"{depth['path']} ({'Z channel' if fmt == 'exr-z' else 'depth PFM'})"
        try:
            z = read_untrusted_depth(path, width=case.output.width,
                                     height=case.output.height,
                                     max_bytes=self.limits.output_mb * 1024 * 1024,
                                     file_format=fmt)
        except ImageMissing:
            raise RenderError(f"bad output: the program claims depth-readback but wrote no "
                              f"depth file {what}") from None
        except ImageError as exc:
            raise RenderError(f"bad output: depth {what}: {exc.what}") from None
        bad = ~(np.isfinite(z) & (z >= 0.0) & (z <= 1.0))
        if bad.any():
            y, x = (int(v) for v in np.argwhere(bad)[0])
            raise RenderError(f"bad output: depth {what}: {int(bad.sum())} values not "
                              f"finite or outside [0, 1]; first {float(z[y, x]):.6g} at pixel "
                              f"(x={x}, y={y})")
        return z


def _log(done: Completed) -> str:
    parts = []
    if done.stderr.strip():
        parts.append("stderr (tail):\n" + done.stderr)
    if done.stdout.strip():
        parts.append("stdout (tail):\n" + done.stdout)
    return "\n".join(parts)
