"""The user pages describe behaviour and measured figures, not the project's history.

The pages checked are every Markdown page of the docs site (``docs/**/*.md``) except
``changelog.md`` (the release history, ``CHANGELOG.md`` included) and ``contributing.md``
(how the baselines were tuned, for contributors), and except the build's own folders
(``_build/``, ``_generated/``) and the generated pages on disk (``tasks/``,
``reference/arguments.md``), which are checked as the generator writes them
(``docs/_ext/um_docs.py``: the task pages with their ``benchmarks/BASELINES.md``
sections, the task index, the arguments page); the files the pages pull in with
``{include}``; and ``README.md``. None of them may hold:

* a reference to one of our issues: ``issue 13``, ``issues 5, 6``, ``issue #13``, or a
  bare ``#13``. Another project's issue is written as a link whose target is its URL
  (``[BenchMARL#94](https://github.com/facebookresearch/BenchMARL/issues/94)``) or in
  GitHub's cross-repository form (``facebookresearch/BenchMARL#94``): a ``#`` and digits
  inside a Markdown link's text or URL, or right after ``owner/repo``, is allowed, and
  so is a ``#`` right after a letter, digit or ``/`` (anchors, colours, URLs);
* a work session: ``session 6``, ``sessions 5-6``, or ``the earlier sessions`` /
  ``this session`` / ``previous session`` (a tool's own "session files" are fine);
* a work target's status: a figure followed by ``: met`` or ``: missed`` (``8x: met``,
  ``500 k: met``, ``3x (issue 13): missed``), or ``target`` within a clause of ``met`` /
  ``missed`` (``target 20x: met``, ``the 2-degree target is met``, ``met the targets``). A study's stated
  acceptance criterion is a "threshold" or "criterion";
* a sentence that calls the scripted baselines an "upper bound" or a "ceiling" without
  saying it is of success (they bound success, not return: a learned policy can score a
  higher return or form faster).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
NOT_USER_PAGES = {DOCS / "changelog.md", DOCS / "contributing.md"}
GENERATED = {DOCS / "_build", DOCS / "_generated", DOCS / "tasks"}

_ISSUE = re.compile(r"\bissues? #?\d+(?:\s*(?:,|and)\s*#?\d+)*", re.I)
_HASH = re.compile(r"(?<![\w/&#])#\d+\b")
_LINK = re.compile(r"\[[^\]\n]*\]\([^)\s]*\)")
_CROSS_REPO = re.compile(r"[\w.-]+/[\w.-]+#\d+")
_SESSION = re.compile(r"\bsessions? \d+|\b(?:earlier|previous|last|this|next|later|same|other) sessions?\b", re.I)
_STATUS = re.compile(r"\d[\d.,]*\s*(?:x|k|M|%)?\s*(?:\([^)\n]*\))?:\s*(?:met|missed)\b", re.I)
_TARGET = re.compile(r"\btargets?\b[^.;|\n]{0,40}?\b(?:met|missed)\b"
                     r"|\b(?:met|meets?|missed|miss(?:es)?)\b[^.;|\n]{0,20}?\btargets?\b", re.I)
_SENTENCE = re.compile(r"[^.!?\n|]+(?:\n(?!\n)[^.!?\n|]+)*")
_BOUND = re.compile(r"\bupper bounds?\b|\bceilings?\b|\bbound what\b", re.I)


def problems(text: str) -> list[str]:
    """What in ``text`` breaks the rules of the module's docstring, one line each."""
    found = []

    def line(pos: int) -> int:
        return text.count("\n", 0, pos) + 1

    for m in _ISSUE.finditer(text):
        found.append(f"line {line(m.start())}: issue reference {m.group()!r}")
    allowed = [m.span() for m in _LINK.finditer(text)] + [m.span() for m in _CROSS_REPO.finditer(text)]
    for m in _HASH.finditer(text):
        if not any(a <= m.start() < b for a, b in allowed):
            found.append(f"line {line(m.start())}: bare issue number {m.group()!r} (link it or name its repository)")
    for m in _SESSION.finditer(text):
        found.append(f"line {line(m.start())}: work session {m.group()!r}")
    for rx in (_STATUS, _TARGET):
        for m in rx.finditer(text):
            found.append(f"line {line(m.start())}: work target {m.group()!r}")
    for m in _SENTENCE.finditer(text):
        s = m.group()
        if _BOUND.search(s) and re.search(r"scripted|baseline", s, re.I) and not re.search(r"success", s, re.I):
            found.append(f"line {line(m.start())}: a bound of the scripted baselines not said to be of success: "
                         f"{' '.join(s.split())!r}")
    return found


def user_pages() -> list[Path]:
    out = []
    for p in sorted(DOCS.rglob("*.md")):
        if p in NOT_USER_PAGES or any(g in p.parents for g in GENERATED) or p == DOCS / "reference" / "arguments.md":
            continue
        out.append(p)
    return out + [ROOT / "README.md"]


def included(page: Path) -> list[Path]:
    """The files ``page`` pulls in with ``{include}`` that are in the repository."""
    out = []
    for m in re.finditer(r"```\{include\}\s+(\S+)", page.read_text()):
        path = (page.parent / m.group(1)).resolve()
        if path.exists() and not any(g in path.parents for g in GENERATED):
            out.append(path)
    return out


PAGES = user_pages()
INCLUDED = sorted({f for p in PAGES if p not in NOT_USER_PAGES for f in included(p)} - set(PAGES) -
                  {ROOT / "CHANGELOG.md"})


def test_the_pages_are_found():
    names = {p.name for p in PAGES}
    assert {"index.md", "baselines.md", "speed.md", "limits.md", "fidelity.md", "README.md"} <= names
    assert "changelog.md" not in names and "contributing.md" not in names
    assert ROOT / "benchmarks" / "results" / "fidelity.md" in INCLUDED


@pytest.mark.parametrize("page", PAGES + INCLUDED, ids=lambda p: str(p.relative_to(ROOT)))
def test_a_user_page_states_behaviour_not_history(page):
    found = problems(page.read_text())
    assert not found, f"{page.relative_to(ROOT)}:\n" + "\n".join(found)


def test_the_generated_pages_state_behaviour_not_history():
    pytest.importorskip("sphinx")
    sys.path.insert(0, str(DOCS / "_ext"))
    import um_docs

    from undulating_marl.envs.tasks import TASKS

    pages = {f"tasks/{n}.md": um_docs.task_page(n) for n in TASKS}
    pages["tasks/index.md"] = um_docs.tasks_index()
    pages["reference/arguments.md"] = um_docs.arguments_page()
    found = [f"{name}: {p}" for name, text in pages.items() for p in problems(text)]
    assert not found, "\n".join(found)


@pytest.mark.parametrize("text", [
    "the 3x issue 13 asks for", "issues 5, 6", "see #12", "| 8x: met; 15x (issue 13): missed |",
    "500 k: met", "(target 20x: met)", "The 2-degree target is met there.", "every run met the targets", "in session 6",
    "on the machine of the earlier sessions", "The scripted baselines are an upper bound on this task.",
])
def test_the_rules_catch_history(text):
    assert problems(text), text


@pytest.mark.parametrize("text", [
    "[BenchMARL#94](https://github.com/facebookresearch/BenchMARL/issues/94)",
    "facebookresearch/BenchMARL#94", "colour #ff0000 and [a link](page.md#3d-view)", "with its session files",
    "The 2-degree threshold is met there.", "eq. (2) targets", "every `make` target",
    "The scripted baselines are a reference for success, not an upper bound on return.",
    "Sane upper bounds of the size settings.",
])
def test_the_rules_allow_behaviour(text):
    assert not problems(text), problems(text)
