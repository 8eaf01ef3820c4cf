"""One consistent CLI: --version, a description and help on every flag of every command, bench --help."""

from __future__ import annotations

import re
import subprocess

import pytest

from services.commands import COMMANDS
from tests.conftest import REPO, uwbf_cmd


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(uwbf_cmd(*args), capture_output=True, text=True, timeout=60, cwd=REPO)


def undocumented_flags(help_text: str) -> list[str]:
    """Flags in argparse's help output with no help text (neither on their line nor on the next, indented)."""
    lines = help_text.splitlines()
    bad = []
    for i, ln in enumerate(lines):
        m = re.match(r"^  (-[-\w]+(?:[ ,=][^ ].*?)?)(?:  +(\S.*))?$", ln)
        if not m or not ln.startswith("  -"):
            continue
        if m.group(2):
            continue
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if not (nxt.startswith("    ") and nxt.strip()):  # options start at 2 spaces, their help deeper
            bad.append(m.group(1).split()[0].rstrip(","))
    return bad


def test_version():
    r = run("--version")
    assert r.returncode == 0 and re.match(r"^uwbf \d+\.\d+", r.stdout), r.stdout


def test_bench_help_exits_0_and_lists_only_benchmarks_that_run():
    r = run("bench", "--help")
    assert r.returncode == 0 and "benchmarks:" in r.stdout
    listed = re.findall(r"^  (\w+) ", r.stdout, re.M)
    assert "models" not in listed and "bus" in listed
    assert "models" not in COMMANDS.help["bench"]
    for name in listed:
        h = run("bench", name, "--help")
        assert h.returncode == 0, (name, h.stderr[-500:])


@pytest.mark.parametrize("command", sorted(COMMANDS.names()))
def test_every_command_has_a_description_and_help_on_every_flag(command):
    r = run(command, "--help")
    assert r.returncode == 0, (command, r.stderr[-1000:])
    text = r.stdout
    usage_end = text.find("\n\n")
    described = usage_end > 0 and text[usage_end:].strip() and not text[usage_end:].lstrip().startswith(("options:", "positional"))
    # a command with sub-commands may describe each on its usage line instead: "uwbf x a ARGS   (what a does)"
    subcommand_lines = [ln for ln in text.splitlines() if "uwbf " in ln and "(" in ln]
    assert described or len(subcommand_lines) >= 2, f"{command}: no description"
    assert undocumented_flags(text) == [], (command, undocumented_flags(text))


@pytest.mark.parametrize("tool", ["calibrate-offset", "characterize"])
def test_uwb_tools_document_every_flag(tool):
    r = run("uwb", tool, "--help")
    assert r.returncode == 0 and undocumented_flags(r.stdout) == [], (tool, undocumented_flags(r.stdout))


@pytest.mark.parametrize("group", ["uwb", "bench"])
def test_a_command_group_alone_prints_its_tools_and_exits_2(group):
    r = run(group)
    assert r.returncode == 2 and "usage:" in r.stderr
    r = run(group, "nosuch")
    assert r.returncode == 2 and "unknown" in r.stderr and "nosuch" in r.stderr


def test_undocumented_flags_checker_sees_a_missing_help():
    text = "usage: x\n\nDoes x.\n\noptions:\n  -h, --help  show this\n  --seed SEED\n  --config CONFIG  the preset\n"
    assert undocumented_flags(text) == ["--seed"]
