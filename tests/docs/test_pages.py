"""Every code block of every page of the docs site runs as written, in the page's order.

A page runs in a fresh temporary folder (short, under ``/tmp``) that links the
repository's ``baselines``, ``benchmarks``, ``undulating_marl``, ``Makefile`` and
``pyproject.toml``, so that nothing it writes lands in the checkout as long as its
commands write under ``out/`` or ``runs/``. It runs in one Python process: its Python
blocks share one namespace, as in a notebook, and its shell blocks run line by line
with ``bash`` (a failing line fails the page). Marks, as HTML comments:

* ``<!-- docs-test: skip (why) -->`` on the line before a fence: that block does not run
  (installs, multi-machine commands, diffs);
* ``<!-- docs-test: slow (why) -->``: that block runs only in the slow job (``make
  test-slow``, which sets ``UNDULATING_MARL_SLOW_TESTS=1``): full-size training runs;
* ``<!-- docs-test: requires mod1 mod2 -->`` anywhere in a page: the page runs only where
  those modules import (RLlib and BenchMARL pages run in ``.venv-rllib``). With
  ``UNDULATING_MARL_REQUIRING_PAGES_ONLY`` set (``make test``'s second environment) only
  such pages run: the others ran in the first.

The generated task pages (``docs/tasks/``) are left to ``test_generated.py``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
GENERATED = {DOCS / "tasks", DOCS / "_build", DOCS / "_generated"}
SLOW = bool(os.environ.get("UNDULATING_MARL_SLOW_TESTS"))

_BLOCK = re.compile(r"(?:<!-- docs-test: (?P<mark>skip|slow)[^\n]*-->\n)?```(?P<lang>[\w{}-]*)[^\n]*\n(?P<code>.*?)```",
                    re.S)
_REQUIRES = re.compile(r"<!-- docs-test: requires ([\w. ]+) -->")


def pages() -> list[Path]:
    out = []
    for p in sorted(DOCS.rglob("*.md")):
        if any(g in p.parents for g in GENERATED) or p.name == "arguments.md":
            continue
        out.append(p)
    return out


def blocks(page: Path) -> list[dict]:
    """The page's runnable blocks: ``{"line", "lang", "code"}`` in order."""
    text = page.read_text()
    out = []
    for m in _BLOCK.finditer(text):
        lang = m.group("lang")
        if lang not in ("python", "bash") or m.group("mark") == "skip" or (m.group("mark") == "slow" and not SLOW):
            continue
        out.append({"line": text.count("\n", 0, m.start("lang")) + 1, "lang": lang, "code": m.group("code")})
    return out


def requirements(page: Path) -> list[str]:
    return [mod for m in _REQUIRES.finditer(page.read_text()) for mod in m.group(1).split()]


def _available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


# Runs a page's blocks in one interpreter: Python blocks exec'd in one namespace, shell lines
# through bash; a failure says which block and line of the page.
_DRIVER = r'''
import json, subprocess, sys, traceback
page, blocks = sys.argv[1], json.loads(sys.stdin.read())
ns = {"__name__": "__main__"}
for b in blocks:
    where = f"{page}:{b['line']}"
    if b["lang"] == "python":
        try:
            exec(compile(b["code"], where, "exec"), ns)
        except BaseException:
            traceback.print_exc()
            sys.exit(f"FAILED: the Python block at {where}")
    else:
        for cmd in b["code"].splitlines():
            cmd = cmd.split("  #")[0].strip()
            if not cmd or cmd.startswith("#"):
                continue
            r = subprocess.run(["bash", "-c", cmd])
            if r.returncode:
                sys.exit(f"FAILED: `{cmd}` (the shell block at {where}) exited {r.returncode}")
'''


PAGES = pages()


def test_the_docs_have_pages_with_code():
    with_code = [p for p in PAGES if blocks(p)]
    assert len(with_code) >= 10, [str(p) for p in with_code]
    tutorials = {p.stem for p in (DOCS / "tutorials").glob("*.md")} - {"index"}
    assert {"first_episode", "sb3_ippo", "torchrl_mappo", "benchmarl", "rllib", "own_dem", "extending",
            "evaluate"} <= tutorials
    for p in PAGES:
        for m in re.finditer(r"<!-- docs-test: (\w+)", p.read_text()):
            assert m.group(1) in ("skip", "slow", "requires"), f"{p}: unknown docs-test mark {m.group(1)!r}"


def test_no_tutorial_block_is_skipped_but_an_install_line():
    """A tutorial cannot rot: every Python and shell block of it runs in the suite, except
    blocks that only install packages (``pip install ...``)."""
    for page in sorted((DOCS / "tutorials").glob("*.md")):
        text = page.read_text()
        for m in _BLOCK.finditer(text):
            if m.group("mark") != "skip":
                continue
            lines = [ln.split("#")[0].strip() for ln in m.group("code").splitlines()]
            commands = [c for ln in lines if ln for c in ln.split("&&")]
            assert commands and all(c.strip().startswith("pip install") for c in commands), (
                f"{page.name}:{text.count(chr(10), 0, m.start()) + 1}: a skipped block that is not an install line")


@pytest.fixture
def workdir():
    """A short folder under /tmp: Ray's socket paths under it must stay within 107 bytes."""
    path = Path(tempfile.mkdtemp(prefix="um-docs-", dir="/tmp" if os.path.isdir("/tmp") else None))
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.mark.parametrize("page", [p for p in PAGES if blocks(p)], ids=lambda p: str(p.relative_to(DOCS)))
def test_page_runs_as_written(page, workdir):
    tmp_path = workdir
    missing = [m for m in requirements(page) if not _available(m)]
    if missing:
        pytest.skip(f"{page.name} needs {missing} (make test's .venv-rllib has them)")
    if os.environ.get("UNDULATING_MARL_REQUIRING_PAGES_ONLY") and not requirements(page):
        pytest.skip(f"{page.name} runs in the first environment (make test's second one runs only the pages "
                    "that need its extras)")
    for name in ("baselines", "benchmarks", "undulating_marl", "Makefile", "pyproject.toml"):
        os.symlink(ROOT / name, tmp_path / name)
    env = dict(os.environ)
    bindir = os.path.dirname(sys.executable)
    env.update(PATH=bindir + os.pathsep + env.get("PATH", ""), MPLBACKEND="Agg", HOME=str(tmp_path / "home"),
               VENV=os.path.dirname(bindir),  # `make` targets use this environment (VENV ?= .venv)
               PYTHONPATH=str(ROOT) + os.pathsep + env.get("PYTHONPATH", ""))
    env.pop("RAY_ADDRESS", None)
    r = subprocess.run([sys.executable, "-c", _DRIVER, str(page.relative_to(ROOT))], input=json.dumps(blocks(page)),
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"{page.relative_to(ROOT)}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
