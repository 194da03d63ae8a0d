"""Shared CLI plumbing: dataclass fields as flags (their docstrings as --help), one-line errors."""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import sys
import textwrap
from typing import Callable

from moma_ac.util.cli_args import add_option, task_help
from moma_ac.util.errors import MomaError, one_line_warnings


def field_docs(cls) -> dict[str, str]:
    """The string literal after each dataclass field (CleanRL/tyro style), for every class in the MRO."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__[:-1]):
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body
        for node, nxt in zip(body, body[1:]):
            if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
                docs[node.target.id] = str(nxt.value.value)
    return docs


# flags named after what they are where the field's name says less (config.json keeps the field names); the
# field's own flag stays as a deprecated alias (moma_ac.util.cli_args)
FLAG_NAMES = {"eval_weights": "--coverage-omegas", "utility_weights": "--eum-omegas"}


def add_dataclass_flags(parser: argparse.ArgumentParser, cls, skip=(), defaults_none: bool = False) -> None:
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        own = "--" + f.name.replace("_", "-")
        flag = FLAG_NAMES.get(f.name, own)
        old = (own,) if flag != own else ()
        default = f.default
        kind = type(default)
        if f.name == "task":
            from moma_ac.core.testbed import TASKS  # here: the other CLIs' --help need no gymnasium import
            doc = task_help(TASKS)
        else:
            doc = docs.get(f.name, "")
        help_ = f"{doc} (default: {default})"
        dflt = None if defaults_none else default
        if kind is tuple:
            add_option(parser, flag, *old, dest=f.name, type=int, nargs="+", default=dflt, help=help_)
        elif kind is bool:  # --flag / --no-flag (type=bool would read "False" as True)
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=dflt, help=help_)
        else:
            add_option(parser, flag, *old, dest=f.name, type=kind, default=dflt, help=help_)


def algo_overrides(args: argparse.Namespace, config_cls) -> dict:
    """The hyperparameter flags a user gave (defaults_none flags left at None are not overrides); nargs lists
    as the tuples the config holds."""
    fields = {f.name for f in dataclasses.fields(config_cls)}
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in vars(args).items() if k in fields and v is not None}


def run_cli(prog: str, main: Callable[[list[str] | None], int], argv=None) -> None:
    """Run `main`; a MomaError becomes one line on stderr and exit code 2, a MomaWarning one line. SIGINT and
    SIGTERM alike unwind like Ctrl-C (finally blocks run: Ray shut down, files closed; a trainer writes its
    checkpoint first, moma_ac.util.stop) and exit 128 + the signal: 130 (SIGINT), 143 (SIGTERM), one line."""
    from moma_ac.util import stop

    # SIGINT too, even when started where SIGINT is ignored (a background job of a script)
    stop.install()
    one_line_warnings(prog)
    try:
        code = main(argv)
    except MomaError as e:
        print(f"{prog}: error: {' '.join(str(e).splitlines())}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt as e:
        e = stop.as_interrupted(e)
        print(f"{prog}: interrupted by {stop.signal_name(e.signum)}{' ' + str(e) if str(e) else ''}", file=sys.stderr)
        code = e.exit_code
    sys.exit(code)
