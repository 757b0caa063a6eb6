"""Grading: a class's submissions through the suite, scored by a rubric (docs/grading.md).

One concept a module:

- :mod:`~renderconf.grading.rubric` — :class:`Rubric`, the rubric file's model: points per
  stage and per case (id or glob; later entries override), the tolerance profile each case
  is judged with and the rasterizer precision a command submission may claim (judging is
  the grader's decision, never the submission's), and partial credit as a function of the
  verdict and the metrics (:meth:`Rubric.credit`); ``file: key: expected`` errors
  (:class:`RubricError`).
- :mod:`~renderconf.grading.submission` — one submission folder (``submission.toml``: a
  command, or a vertex and fragment shader) as the target it is run as; a missing or
  malformed file is an error of that submission, never an exception. A submission that
  says how it is to be judged (``judged_as``, ``informative``) is refused.
- :mod:`~renderconf.grading.selection` — the library cases graded and the hidden cases.
- :mod:`~renderconf.grading.build` — a command submission's working copy and its build,
  in the sandbox, sealed before its renders.
- :mod:`~renderconf.grading.scoring` — each case's points from its result, every value
  rounded to the rubric's ``round_to`` (:func:`round_points`; totals are sums of the
  rounded parts), and why the maximum is what it is.
- :mod:`~renderconf.grading.grade` — :func:`grade_submission` (its build, one run of the
  visible cases and one of the hidden cases, its outputs) and :func:`grade_all` (every
  submission of a folder, ``jobs`` at a time; a broken submission, or a crash while
  grading one, never stops the others).
- :mod:`~renderconf.grading.exports` — ``score.json``, ``score.html`` (the template
  reports/templates/score_sheet.html.j2), Gradescope's ``results.json`` and
  ``gradebook.csv``.

Hidden cases run into ``OUT/_hidden/SUBMISSION/`` (the instructor's full report). The
student's folder ``OUT/SUBMISSION/`` names them only by id, title, stage, verdict and
points: no reason, failures, logs or images, since a reason or a log can carry what the
student's program printed, and the program is given the whole case.

The names below are those the command line, the benchmarks and the tests use.
"""

from renderconf.grading.exports import (
    GRADEBOOK,
    HIDDEN_FOLDER,
    gradescope,
    score_sheet,
    write_gradebook,
)
from renderconf.grading.grade import GradeOptions, grade_all, grade_submission
from renderconf.grading.rubric import (
    Rubric,
    RubricError,
    load_rubric,
    parse_rubric,
    points_text,
    round_points,
)
from renderconf.grading.scoring import (
    CaseScore,
    SubmissionScore,
    score_results,
    submission_score,
)
from renderconf.grading.selection import load_hidden_cases, select_cases
from renderconf.grading.submission import Submission, find_submissions, load_submission

__all__ = [
    "GRADEBOOK",
    "HIDDEN_FOLDER",
    "CaseScore",
    "GradeOptions",
    "Rubric",
    "RubricError",
    "Submission",
    "SubmissionScore",
    "find_submissions",
    "grade_all",
    "grade_submission",
    "gradescope",
    "load_hidden_cases",
    "load_rubric",
    "load_submission",
    "parse_rubric",
    "points_text",
    "round_points",
    "score_results",
    "score_sheet",
    "select_cases",
    "submission_score",
    "write_gradebook",
]
