"""``symreward expr``: inspect expressions of the shaping language."""

from __future__ import annotations

import json

import click


@click.group("expr")
def expr() -> None:
    """Inspect reward-shaping expressions (prefix or infix form)."""


@expr.command("show", context_settings={"ignore_unknown_options": True})
@click.argument("text", metavar="EXPR", nargs=-1, required=True, type=click.UNPROCESSED)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--with-action", is_flag=True, help="Allow the 'action' terminal.")
@click.option("--timeout", "timeout_s", type=click.FloatRange(min=0.1, max=600), default=2.0,
              show_default=True, help="Seconds allowed for sympy simplification.")
@click.option("--env", default=None, metavar="ENV",
              help="Read EXPR with this environment's variables, e.g. MountainCar-v0 "
                   "(position, velocity) or Acrobot-v1. Default: CartPole's x, v, theta, omega.")
def show(text: tuple[str, ...], as_json: bool, with_action: bool, timeout_s: float,
         env: str | None = None) -> None:
    """Show the tree, size, depth, prefix and infix forms, simplified form and LaTeX of EXPR.

    EXPR is DEAP prefix form, e.g. 'sub(1, div(x, 2.4))', or infix form, e.g. '1 - x/2.4'.
    Quote it for the shell.
    """
    from symreward.expr import ExprError, make_pset, parse_expr, simplify_tree, tree_dict, tree_text

    source = " ".join(text)
    if env is not None:
        from symreward.envs.spec import env_spec
        from symreward.expr import reading_pset

        try:
            spec = env_spec(env)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="'--env'") from None
        pset = reading_pset(with_action=with_action, env=spec)
    else:
        pset = make_pset(with_action=True, division="any") if with_action else None
    try:
        tree = parse_expr(source, pset)
    except ExprError as exc:
        raise click.BadParameter(str(exc) + _action_hint(source, with_action, env),
                                 param_hint="EXPR") from None
    info = simplify_tree(tree, timeout_s=timeout_s)
    if as_json:
        click.echo(json.dumps({
            "input": source,
            "prefix": info.prefix,
            "infix": info.infix,
            "size": info.size,
            "depth": info.depth,
            "simplified": info.simplified,
            "simplified_prefix": info.simplified_prefix,
            "simplify_status": info.status,
            "latex": info.latex,
            "tree": tree_dict(tree),
        }))
        return
    simplified = info.simplified if info.simplified is not None else f"(none: {info.status})"
    click.echo(tree_text(tree))
    click.echo(f"size:       {info.size}")
    click.echo(f"depth:      {info.depth}")
    click.echo(f"prefix:     {info.prefix}")
    click.echo(f"infix:      {info.infix}")
    click.echo(f"simplified: {simplified}")
    click.echo(f"latex:      {info.latex}")


def _action_hint(source: str, with_action: bool, env: str | None = None) -> str:
    """A pointer to ``--with-action`` when EXPR parses once the 'action' terminal is allowed."""
    from symreward.envs.spec import env_spec
    from symreward.expr import ExprError, parse_expr, reading_pset

    if with_action:
        return ""
    try:  # (CartPole's set with the action: the same names as make_pset's division="any")
        parse_expr(source, reading_pset(with_action=True,
                                        env=None if env is None else env_spec(env)))
    except ExprError:
        return ""
    return " ('action' is allowed with --with-action)"
