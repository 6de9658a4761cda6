"""The ``symreward`` command line: a thin click front over the library.

Each command lives in ``symreward.commands.<topic>`` (or ``symreward.analysis.commands``, the top-level ``analysis/``) and only parses
options, calls library functions and prints. Heavy imports (torch, sympy, matplotlib) happen
inside the commands, so ``symreward --help`` stays fast.
"""

from __future__ import annotations

import warnings
from typing import Any

import click

from symreward.commands.evolve import evolve, random_search
from symreward.commands.experiment import experiment
from symreward.commands.expr import expr
from symreward.commands.train import train
from symreward.commands.evaluate import evaluate
from symreward.commands.bench import bench
from symreward.commands.bench_backends import bench_backends
from symreward.analysis.commands import analyze, inspect_cmd


class OneLineErrors(click.Group):
    """A click group whose usage errors are the one ``Error:`` line the README promises.

    click prints a usage error with the command's usage line and a "Try ... --help" hint when
    the error carries its context; dropping the context leaves ``Error: <message>`` and exit 2.
    Subcommands parse and run inside :meth:`invoke`, so this covers them and nested groups.
    """

    def make_context(self, info_name: str | None, args: list[str],
                     parent: click.Context | None = None, **extra: Any) -> click.Context:
        try:
            return super().make_context(info_name, args, parent, **extra)
        except click.UsageError as exc:
            raise _without_preamble(exc) from None

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except click.UsageError as exc:
            raise _without_preamble(exc) from None


def _without_preamble(exc: click.UsageError) -> click.UsageError:
    exc.ctx = None
    return exc


@click.group(cls=OneLineErrors,
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="symreward")
@click.pass_context
def main(ctx: click.Context) -> None:
    """Discover reward-shaping functions by genetic programming and analyse them."""
    previous = warnings.formatwarning
    warnings.formatwarning = _one_line_warning
    ctx.call_on_close(lambda: setattr(warnings, "formatwarning", previous))


def _one_line_warning(message: Warning | str, category: type[Warning], filename: str,
                      lineno: int, line: str | None = None) -> str:
    """A warning as the user reads it: one line, without the internal file and line number."""
    return f"warning: {message}\n"


main.add_command(evolve)
main.add_command(random_search)
main.add_command(expr)
main.add_command(experiment)
main.add_command(train)
main.add_command(evaluate)
main.add_command(bench)
main.add_command(bench_backends)
main.add_command(analyze)
main.add_command(inspect_cmd)


if __name__ == "__main__":  # pragma: no cover
    main()
