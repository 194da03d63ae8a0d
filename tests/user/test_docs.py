"""The README and docs/ as a user reads them: every command in their bash blocks exists, every flag it shows is
one the command accepts (read from its own --help), every script and relative link points at a file. The
commands that take minutes run elsewhere (test_demo, test_user_path, the CLI and ROS tests); this keeps the
text from drifting from the tools."""
import re
import shlex
import subprocess

import pytest

from conftest import BIN, REPO

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
# subcommands whose flags live in the subcommand's own help
SUBCOMMANDS = {"moma-stack": "up"}


def bash_lines(page):
    """Command lines of the page's ```bash blocks: comments dropped, continuations joined, && split."""
    out, block = [], None
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            block = [] if line.strip() == "```bash" and block is None else None
            continue
        if block is not None:
            out.append(line.split(" #")[0].rstrip() if not line.lstrip().startswith("#") else "")
    joined = "\n".join(out).replace("\\\n", " ")  # a trailing backslash continues the command
    cmds = []
    for line in joined.splitlines():
        for part in line.split("&&"):
            part = part.strip().strip("()").strip()
            if part:
                cmds.append(part)
    return cmds


def commands():
    found = []
    for page in PAGES:
        for cmd in bash_lines(page):
            found.append((page.relative_to(REPO).as_posix(), cmd))
    return found


def test_the_pages_have_commands_to_check():
    tools = {cmd.split()[0] for _, cmd in commands()}
    assert {"moma-train", "moma-eval", "moma-export", "moma-stack", "moma-pref", "moma-dashboard",
            "moma-sweep", "moma-report", "scripts/test.sh"} <= tools


_help = {}


def help_text(tool: str) -> str:
    if tool not in _help:
        sub = [SUBCOMMANDS[tool]] if tool in SUBCOMMANDS else []
        r = subprocess.run([str(BIN / tool), *sub, "--help"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{tool} --help: {r.stderr[-500:]}"
        _help[tool] = r.stdout
    return _help[tool]


@pytest.mark.parametrize("page, cmd", [c for c in commands() if c[1].startswith("moma-")],
                         ids=lambda v: v if "/" in str(v) and len(str(v)) < 40 else None)
def test_every_moma_command_and_flag_in_the_docs_exists(page, cmd):
    tool = cmd.split()[0]
    assert (BIN / tool).is_file(), f"{page}: {tool} is not installed by scripts/setup.sh"
    # what follows --ros-args belongs to ROS (a node takes no argparse flags: it has no --help to ask)
    flags = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", cmd.split("--ros-args")[0])) - {"--help"}
    if not flags and "--ros-args" in cmd:
        return
    text = help_text(tool)
    missing = sorted(f for f in flags if not re.search(rf"(?<![\w-]){re.escape(f)}(?![\w-])", text))
    assert not missing, f"{page}: `{cmd}` uses {missing}, which `{tool} --help` does not list"
    if " ..." not in cmd:  # a command shown whole must carry the required flags (usage outside [brackets])
        usage = text.split("\n\n")[0]
        while re.search(r"\[[^\[\]]*\]", usage):
            usage = re.sub(r"\[[^\[\]]*\]", "", usage)
        required = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", usage))
        assert required <= flags, f"{page}: `{cmd}` lacks {sorted(required - flags)}, which {tool} requires"


@pytest.mark.parametrize("page, cmd", [c for c in commands() if re.match(r"(python |)(bench|scripts)/", c[1])])
def test_every_script_in_the_docs_exists(page, cmd):
    words = shlex.split(cmd)
    path = words[1] if words[0] == "python" else words[0]
    assert (REPO / path).is_file(), f"{page}: {path} does not exist"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
        if re.match(r"[a-z]+://", target):
            continue
        assert (page.parent / target).exists(), f"{page.name}: link {target} points at nothing"


def test_the_readme_reads_in_a_minute():
    text = (REPO / "README.md").read_text()
    assert len(text) < 8000 and "```mermaid" in text and "media/dashboard.png" in text
    assert "scripts/test.sh" in text  # the test command CI runs (.ci/run)


# --- one CLI grammar (issue 41 item 5): every moma-* command's parser, as argparse builds it ---
# (module, the command's name); the ROS nodes (moma-trainer-node, sim_node, policy_node) take ROS parameters
CLIS = {"moma-train": "moma_ac.cli.train", "moma-eval": "moma_ac.cli.evaluate", "moma-export": "moma_ac.cli.export",
        "moma-sweep": "moma_ac.cli.sweep", "moma-report": "moma_ac.cli.report",
        "moma-overestimate": "moma_ac.cli.overestimate", "moma-render": "moma_ac.cli.render",
        "moma-capsule": "moma_ac.cli.capsule", "moma-distill": "moma_ac.cli.distill",
        "moma-stack": "moma_bringup.stack", "moma-pref": "moma_bringup.pref", "moma-record": "moma_bringup.record",
        "moma-dashboard": "moma_bringup.dashboard", "moma-announce": "moma_trainer.announce", "moma-urdf": "moma_ac.cli.urdf",
        "moma-keys": "moma_ac.cli.keys"}
# spellings of earlier versions: hidden aliases now, never a listed option
RETIRED = {"--preference", "--bundle", "--weights", "--eval-weights", "--utility-weights"}
TAKES_A_BUNDLE = {"moma-eval", "moma-export", "moma-render", "moma-distill", "moma-stack up", "moma-dashboard",
                  "moma-announce"}


class _Captured(Exception):
    def __init__(self, parser):
        self.parser = parser


def parsers():
    """{command (and subcommand): its ArgumentParser}, captured at the command's parse_args."""
    import argparse
    import importlib

    out = {}
    for name, module in CLIS.items():
        def capture(self, *a, **k):
            raise _Captured(self)
        saved = argparse.ArgumentParser.parse_known_args
        argparse.ArgumentParser.parse_known_args = capture
        try:
            importlib.import_module(module).main([])
        except _Captured as c:
            out[name] = c.parser
        finally:
            argparse.ArgumentParser.parse_known_args = saved
        for action in out[name]._actions:
            if isinstance(action, argparse._SubParsersAction):
                out.update({f"{name} {sub}": p for sub, p in action.choices.items()})
    return out


def test_every_moma_command_is_in_the_grammar_check():
    scripts = re.findall(r'^(moma-[a-z]+) = ', (REPO / "training" / "pyproject.toml").read_text(), re.M)
    tools = re.findall(r'"(moma-[a-z]+) moma_', (REPO / "scripts" / "setup.sh").read_text())
    assert set(scripts) | set(tools) - {"moma-trainer-node"} == set(CLIS)


def test_every_moma_command_speaks_one_grammar():
    import argparse

    from moma_ac import TASKS
    from moma_ac.util import cli_args

    found = parsers()
    assert set(CLIS) <= set(found)
    problems = []
    for name, parser in found.items():
        visible = [a for a in parser._actions if a.help is not argparse.SUPPRESS
                   and not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]
        for a in visible:
            label = "/".join(a.option_strings) or a.dest
            if not (a.help or "").strip():
                problems.append(f"{name} {label}: no help text")
            shown = parser._get_formatter()._expand_help(a) if a.help else ""
            if shown.count("(default:") > 1 or "(default: None)" in shown:
                problems.append(f"{name} {label}: help shows '(default: None)' or two defaults")
            if set(a.option_strings) & RETIRED:
                problems.append(f"{name} {label}: a retired spelling listed as an option")
            if "--omega" in a.option_strings and not isinstance(a, cli_args._OmegaAction):
                problems.append(f"{name} --omega: not the shared omega grammar (cli_args.add_omega)")
            if a.option_strings and "bundle" in a.dest:
                problems.append(f"{name} {label}: the bundle is a positional argument")
            if "--task" in a.option_strings and not all(t in a.help for t in TASKS):
                problems.append(f"{name} --task: its help does not list the task ids")
        hidden = [a for a in parser._actions if a.help is argparse.SUPPRESS and a.option_strings]
        for a in hidden:  # every hidden option is a deprecated alias that says so
            if not type(a).__name__ == "Deprecated":
                problems.append(f"{name} {a.option_strings}: hidden, and not a deprecated alias")
        positionals = [a for a in visible if not a.option_strings]
        if name in TAKES_A_BUNDLE and not any("BUNDLE" in (a.metavar or a.dest.upper()) or "bundle" in a.dest
                                              for a in positionals):
            problems.append(f"{name}: takes a bundle, but not as a positional argument")
        omega_like = [a for a in visible if a.option_strings and a.nargs == "+" and a.type is float]
        problems += [f"{name} {a.option_strings}: omega values through another flag than --omega" for a in omega_like]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("argv, notice", [
    (["moma-stack", "up", "--bundle", "B", "--preference", "0.5", "0.5"],
     ["--bundle is deprecated: use the positional BUNDLE", "--preference is deprecated: use --omega"]),
    (["moma-eval", "RUN", "--weights", "3", "--utility-weights", "4"],
     ["--weights is deprecated: use --coverage-omegas", "--utility-weights is deprecated: use --eum-omegas"]),
    (["moma-train", "--eval-weights", "3"], ["--eval-weights is deprecated: use --coverage-omegas"]),
    (["moma-render", "B", "--omega", "1,0", "--omega", "0", "1", "--out", "x.gif"], ["deprecated: use --omega 1 0"]),
    (["moma-announce", "B", "--weights"], ["--weights is deprecated: use --send-weights"]),
    (["moma-dashboard", "--bundle", "B"], ["--bundle is deprecated: use the positional BUNDLE"]),
])
def test_old_spellings_still_parse_with_one_line_notice_each(argv, notice, capsys):
    """Scripts users wrote keep working: an old spelling parses to what the new one gives, plus one line."""
    import argparse

    parser = parsers()[" ".join(argv[:2]) if argv[0] == "moma-stack" else argv[0]]
    args = parser.parse_args(argv[2:] if argv[0] == "moma-stack" else argv[1:])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == len(notice) and all(n in line for n, line in zip(notice, err)), err
    if argv[0] == "moma-stack":
        from moma_ac.util.cli_args import bundle_of
        assert bundle_of(parser, args) == "B" and args.preference == [0.5, 0.5]
    if argv[0] == "moma-render":
        assert args.omega == [[1.0, 0.0], [0.0, 1.0]]
    if argv[0] == "moma-eval":
        assert (args.weights, args.utility_weights) == (3, 4)
    assert isinstance(args, argparse.Namespace)
