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
