"""The grammar every moma-* command shares (argparse only, no ROS, no torch).

- omega is written one way: `--omega 0.8 0.2` (one value per objective); positional only where omega is the
  command's subject (moma-pref). `add_omega` also reads the old comma form (`--omega 0.8,0.2`) with a notice.
- a bundle is a positional argument (`moma-stack up BUNDLE`, `moma-dashboard BUNDLE`, ...).
- spellings of earlier versions (`--preference`, `--bundle`, `--weights`, ...) keep working as hidden aliases
  that print one line, `PROG: warning: --old is deprecated: use --new`, so that scripts users wrote do not break.
"""
from __future__ import annotations

import argparse
import sys

_warned: set[tuple[str, str]] = set()


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults shown where they say something: not `(default: None)`, not `(default: False)` for a switch,
    not twice where the help already states its default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action)


def deprecation_notice(prog: str, old: str, new: str) -> None:
    """One line on stderr, once per process and spelling."""
    if (prog, old) not in _warned:
        _warned.add((prog, old))
        print(f"{prog}: warning: {old} is deprecated: use {new}", file=sys.stderr)


def _deprecated_action(base: type[argparse.Action], prog: str, new: str) -> type[argparse.Action]:
    class Deprecated(base):
        def __call__(self, parser, namespace, values, option_string=None):
            deprecation_notice(prog, option_string, new)
            super().__call__(parser, namespace, values, option_string)
    return Deprecated


def _action_class(parser: argparse.ArgumentParser, action) -> type[argparse.Action]:
    return action if isinstance(action, type) else parser._registry_get("action", action, action)


def add_option(parser, flag: str, *old: str, **kwargs) -> argparse.Action:
    """`parser.add_argument(flag, **kwargs)` plus each spelling in `old` as a hidden alias of it (same dest)
    that prints a one-line deprecation notice."""
    main = parser.add_argument(flag, **kwargs)
    if old:
        base = _action_class(parser, kwargs.get("action", "store"))
        alias = {k: v for k, v in kwargs.items() if k not in ("help", "default", "required", "action", "dest")}
        prog = getattr(parser, "prog", "") or _prog_of(parser)
        parser.add_argument(*old, dest=main.dest, default=argparse.SUPPRESS, help=argparse.SUPPRESS,
                            action=_deprecated_action(base, prog, flag), **alias)
    return main


def _prog_of(group) -> str:
    return getattr(getattr(group, "_container", None) or group, "prog", "")


class _OmegaAction(argparse.Action):
    """Values of one omega (`--omega 0.8 0.2`); the old comma form `0.8,0.2` is read too, with a notice.
    repeat=True: each occurrence appends one omega (a list of omegas)."""

    def __init__(self, *args, repeat: bool = False, prog: str = "", **kwargs):
        self.repeat, self.prog = repeat, prog
        super().__init__(*args, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        omega = []
        for text in values:
            if "," in text:
                deprecation_notice(self.prog or parser.prog, f"{option_string or self.metavar} {text} (comma-separated)",
                                   f"{option_string or ''} {' '.join(t for t in text.split(',') if t)}".strip())
            for part in (t for t in text.split(",") if t.strip()):
                try:
                    omega.append(float(part))
                except ValueError:  # one line, exit 2 (argparse's error() would print the whole usage first)
                    parser.exit(2, f"{parser.prog}: error: {option_string or self.metavar}: {part!r} is not a "
                                   "number (omega is written as values separated by spaces, e.g. --omega 0.8 0.2)\n")
        if self.repeat:
            previous = getattr(namespace, self.dest, None)
            omega = [*(previous or []), omega]
        setattr(namespace, self.dest, omega)


OMEGA_HELP = "one value per objective, >= 0, summing to 1 (a point of the simplex; never normalised)"


def add_omega(parser, help: str, *old: str, flag: str = "--omega", repeat: bool = False, positional: bool = False,
              **kwargs) -> argparse.Action:
    """omega as the project writes it: `--omega W1 W2 ...` (or a positional `OMEGA ...` where omega is the
    command's subject); `old` spellings are deprecated aliases. Parsed as a list of floats (a list of lists
    with repeat=True)."""
    prog = getattr(parser, "prog", "") or _prog_of(parser)
    if positional:
        return parser.add_argument(flag, nargs="+", metavar="OMEGA", action=_OmegaAction, prog=prog,
                                   help=f"{help}: {OMEGA_HELP}", **kwargs)
    main = parser.add_argument(flag, nargs="+", metavar="W", action=_OmegaAction, repeat=repeat, prog=prog,
                               help=f"{help}: {OMEGA_HELP}", **kwargs)
    for spelling in old:
        parser.add_argument(spelling, dest=main.dest, nargs="+", default=argparse.SUPPRESS, help=argparse.SUPPRESS,
                            action=_deprecated_action(_OmegaAction, prog, flag), repeat=repeat, prog=prog)
    return main


def add_bundle(parser, help: str = "policy bundle directory (moma-export --out)") -> None:
    """The bundle as a positional argument; the old `--bundle B` still works (a deprecation notice).
    Call `bundle_of(parser, args)` after parsing."""
    parser.add_argument("bundle", nargs="?", metavar="BUNDLE", help=help)
    prog = getattr(parser, "prog", "")
    parser.add_argument("--bundle", dest="bundle_option", default=None, help=argparse.SUPPRESS,
                        action=_deprecated_action(argparse._StoreAction, prog, "the positional BUNDLE"))


def bundle_of(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """The bundle given (positional, or the deprecated --bundle); a usage error when none or two differ."""
    positional, option = args.bundle, getattr(args, "bundle_option", None)
    if positional and option and positional != option:
        parser.error(f"two bundles given: {positional} and --bundle {option}")
    if not (positional or option):
        parser.error("the following arguments are required: BUNDLE")
    args.bundle = positional or option
    return args.bundle


def task_help(tasks, what: str = "task id", external: bool = True) -> str:
    """Help text of a --task option: the choices listed (and the external entry points where they train)."""
    more = ("; or momaland:<env> / module:factory: a MOMAland or PettingZoo parallel env (docs/training.md)"
            if external else "")
    return f"{what}: {', '.join(tasks)}{more}"
