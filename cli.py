"""The ``symreward`` command line: a thin click front over the library.

Each command lives in ``symreward.commands.<topic>`` (or ``analysis.commands``) and only parses
options, calls library functions and prints. Heavy imports (torch, sympy, matplotlib) happen
inside the commands, so ``symreward --help`` stays fast.
"""

from __future__ import annotations

import click

from symreward.commands.expr import expr


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="symreward")
def main() -> None:
    """Discover reward-shaping functions by genetic programming and analyse them."""


main.add_command(expr)


if __name__ == "__main__":  # pragma: no cover
    main()
