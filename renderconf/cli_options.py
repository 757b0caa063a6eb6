"""Options the commands share the spelling of: ``-o/--output`` for what a command writes,
``--targets`` for the renderers (docs/design.md §8.1). Older spellings keep working as
hidden aliases (:class:`AliasedOption`), so that scripts written for them still run."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click


class AliasedOption(click.Option):
    """A click option with extra spellings that are accepted but not shown in ``--help``."""

    def __init__(self, *args: Any, hidden_aliases: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.hidden_aliases = tuple(hidden_aliases)

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        shown, self.opts = self.opts, [o for o in self.opts if o not in self.hidden_aliases]
        try:
            return super().get_help_record(ctx)
        finally:
            self.opts = shown


def output_option(help_text: str, old: Sequence[str] = (), **kwargs: Any) -> Any:
    """``-o/--output`` (into the parameter ``out``), with the ``old`` spellings hidden."""
    return click.option("-o", "--output", *old, "out", cls=AliasedOption, hidden_aliases=old,
                        type=click.Path(path_type=Path),
                        help=help_text, **kwargs)


#: ``--cluster``: run the work on a Dask cluster (docs/scale.md); shared by ``run`` and
#: ``grade``.
CLUSTER_OPTION = click.option(
    "--cluster", metavar="ADDRESS|local:N", default=None,
    help="Run the cases on a Dask cluster instead of this process: local:N starts N "
         "worker processes here; ADDRESS (tcp://host:8786) is a running `dask scheduler`, "
         "whose workers declare the targets they can run as resources (gl, mitsuba, "
         "sandbox) and are started with DASK_DISTRIBUTED__WORKER__DAEMON=False. Needs "
         "the cluster extra; see docs/scale.md.")
