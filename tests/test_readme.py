"""Every code block of the README runs as written, to its end.

Python blocks run one by one in a fresh interpreter. Shell blocks run line by line
with ``bash``; a block marked ``<!-- readme-test: slow ... -->`` on the line before its
fence runs only in the slow job (``make test-slow``, which sets
``UNDULATING_MARL_SLOW_TESTS=1``), and one marked ``skip`` says why it cannot run here.
Everything runs in a temporary folder that links the repository's ``baselines``,
``undulating_marl``, ``Makefile`` and ``pyproject.toml``, so nothing a block writes
(``out/``, ``runs/``) lands in the checkout.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, "README.md")
SLOW = bool(os.environ.get("UNDULATING_MARL_SLOW_TESTS"))

_BLOCK = re.compile(r"(?:<!-- readme-test: (?P<mark>\w+)[^\n]*-->\n)?```(?P<lang>\w*)\n(?P<code>.*?)```", re.S)


def _blocks() -> list[tuple[int, str, str, str]]:
    """(line, language, mark, code) of every fenced block."""
    text = open(README).read()
    out = []
    for m in _BLOCK.finditer(text):
        line = text.count("\n", 0, m.start("lang")) + 1
        out.append((line, m.group("lang"), m.group("mark") or "", m.group("code")))
    return out


BLOCKS = _blocks()
PYTHON = [b for b in BLOCKS if b[1] == "python"]
SHELL = [b for b in BLOCKS if b[1] in ("bash", "sh", "shell")]


@pytest.fixture
def workdir(tmp_path):
    for name in ("baselines", "undulating_marl", "Makefile", "pyproject.toml", "README.md"):
        os.symlink(os.path.join(ROOT, name), tmp_path / name)
    return tmp_path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    bindir = os.path.dirname(sys.executable)
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    env["VENV"] = os.path.dirname(bindir)  # `make` targets use this environment (VENV ?= .venv)
    env["MPLBACKEND"] = "Agg"
    return env


def test_the_readme_has_the_blocks_this_test_expects():
    assert len(PYTHON) >= 1 and len(SHELL) >= 1  # the rest lives in docs/ (tests/docs/test_pages.py)
    first = BLOCKS[0]
    assert first[1] == "bash" and "make demo" in first[3] and "make test" in first[3]
    for line, lang, mark, _ in BLOCKS:
        assert lang in ("python", "bash"), f"README.md:{line}: a block needs a language (python or bash)"
        assert mark in ("", "slow", "skip"), f"README.md:{line}: unknown readme-test mark {mark!r}"
    assert all(mark == "" for _, _, mark, _ in PYTHON), "every Python block runs in the suite"


@pytest.mark.parametrize("line, lang, mark, code", PYTHON, ids=[f"README.md:{b[0]}" for b in PYTHON])
def test_python_block_runs_to_its_end(line, lang, mark, code, workdir):
    r = subprocess.run([sys.executable, "-c", code], cwd=workdir, env=_env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, f"README.md:{line} failed:\n{r.stderr[-3000:]}"


def _commands(code: str) -> list[str]:
    return [ln.split("  #")[0].strip() for ln in code.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


@pytest.mark.parametrize("line, lang, mark, code", SHELL, ids=[f"README.md:{b[0]}" for b in SHELL])
def test_shell_block_runs(line, lang, mark, code, workdir):
    if mark == "skip":
        pytest.skip(f"README.md:{line} is marked skip in the README (the mark says why)")
    if mark == "slow" and not SLOW:
        pytest.skip(f"README.md:{line} is slow: make test-slow runs it")
    for cmd in _commands(code):
        if cmd.startswith("make test"):
            continue  # the suite itself: that is what runs this test
        r = subprocess.run(["bash", "-c", cmd], cwd=workdir, env=_env(), capture_output=True, text=True,
                           timeout=1800)
        assert r.returncode == 0, f"README.md:{line}: `{cmd}` failed:\n{r.stderr[-3000:]}"
