"""The ``symreward`` command line: a thin click front over the library.

Each command lives in ``symreward.commands.<topic>`` (or ``analysis.commands``) and only parses
options, calls library functions and prints. Heavy imports (torch, sympy, matplotlib) happen
inside the commands, so ``symreward --help`` stays fast.
"""

from __future__ import annotations

import click

from symreward.commands.evolve import evolve, random_search
from symreward.commands.experiment import experiment
from symreward.commands.expr import expr
from symreward.commands.train import train
from symreward.commands.bench import bench
from symreward.commands.bench_backends import bench_backends
from analysis.commands import analyze, inspect_cmd


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="symreward")
def main() -> None:
    """Discover reward-shaping functions by genetic programming and analyse them."""


main.add_command(evolve)
main.add_command(random_search)
main.add_command(expr)
main.add_command(experiment)
main.add_command(train)
main.add_command(bench)
main.add_command(bench_backends)
main.add_command(analyze)
main.add_command(inspect_cmd)


if __name__ == "__main__":  # pragma: no cover
    main()
