"""The product speaks to its users: no word of a tracker or of how the work was organised.

What a user reads (README.md, CHANGELOG.md, docs/*.md) and every tracked Python file must
not point at a ticket ("the issue", "issue's", "issue 17") or name a stretch of work by its
place in a sequence ("eleventh session", "3rd session"). A finding is stated as what was
measured and what it means; when it was made lives in git and CHANGELOG.md.
"""

from __future__ import annotations

import glob
import os
import re
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ORDINALS = ("first second third fourth fifth sixth seventh eighth ninth tenth eleventh twelfth "
            "thirteenth fourteenth fifteenth sixteenth seventeenth eighteenth nineteenth twentieth "
            "twenty-first twenty-second twenty-third twenty-fourth twenty-fifth").split()

# Each pattern is written so that its own source text does not match it.
PATTERNS = {
    "a ticket": re.compile(r"\bthe\s+issue\b", re.IGNORECASE),
    "a ticket's": re.compile(r"\bissue[\u2019']s\b", re.IGNORECASE),
    "a ticket by number": re.compile(r"\bissues?\s+#?\d+", re.IGNORECASE),
    "a numbered stretch of work": re.compile(
        r"\b(?:" + "|".join(ORDINALS) + r"|\d+(?:st|nd|rd|th))[\s-]+sessions?\b", re.IGNORECASE),
}


def checked_files() -> list[str]:
    docs = ["README.md", "CHANGELOG.md"] + sorted(
        os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "docs", "*.md")))
    try:
        tracked = subprocess.run(["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True,
                                 check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: every .py file here
        tracked = sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "**", "*.py"), recursive=True)
                         if "/.venv/" not in p)
    this = os.path.relpath(os.path.abspath(__file__), ROOT)  # names the words on purpose
    return [p for p in docs + tracked if p != this and os.path.isfile(os.path.join(ROOT, p))]


def findings(path: str) -> list[str]:
    with open(os.path.join(ROOT, path), encoding="utf-8", errors="replace") as f:
        text = f.read()
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        for what, pattern in PATTERNS.items():
            for match in pattern.finditer(line):
                found.append(f"{path}:{number}: {what}: {match.group(0)!r}")
    return found


def test_the_patterns_catch_what_they_should_and_spare_the_rest():
    caught = ["as the issue asks", "the issue's rule", "see issue 17", "issues #3 and 4", "in the eleventh session",
              "Twelfth session", "the 3rd session", "a twenty-first session"]
    spared = ["an issue with the budget", "the issuer", "a session of training", "first, the session ends",
              "tissue's", "sessions: 3"]
    for text in caught:
        assert any(p.search(text) for p in PATTERNS.values()), text
    for text in spared:
        assert not any(p.search(text) for p in PATTERNS.values()), text


def test_the_files_read_as_the_product_not_as_its_tracker():
    files = checked_files()
    assert "README.md" in files and any(p.endswith(".py") for p in files)
    found = [line for path in files for line in findings(path)]
    if found:
        pytest.fail(f"{len(found)} line(s) speak of a tracker or of how the work was organised; say what was "
                    f"measured instead:\n" + "\n".join(found[:60]) + ("\n..." if len(found) > 60 else ""))


def flag_helps() -> list[tuple[str, str, str]]:
    """(file, field, help) for every flag of the scripts' Args and SelectionArgs: each field's docstring."""
    import ast

    found = []
    for path in ("ppo_mujoco_modsel.py", "dqn_atari_modsel.py", "command_line.py", "examples/reinforce_cartpole.py"):
        with open(os.path.join(ROOT, path)) as f:
            tree = ast.parse(f.read())
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.name in ("Args", "SelectionArgs"):
                for field, doc in zip(node.body, node.body[1:]):
                    if isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr) and \
                            isinstance(doc.value, ast.Constant) and isinstance(doc.value.value, str):
                        found.append((path, field.target.id, doc.value.value))
    return found


def test_every_flag_has_a_short_help_with_no_date():
    helps = flag_helps()
    assert len(helps) > 60
    long = [f"{path} --{name.replace('_', '-')}: {len(text)} characters" for path, name, text in helps
            if len(text) > 200]
    dated = [f"{path} --{name.replace('_', '-')}" for path, name, text in helps if re.search(r"\b20\d\d-\d\d", text)]
    assert not long and not dated, long + dated


def test_every_file_under_docs_is_linked_from_what_a_user_reads():
    """A table, figure or page under docs/ that nothing links to is evidence nobody finds."""
    pages = [os.path.join(ROOT, "README.md")] + glob.glob(os.path.join(ROOT, "docs", "*.md"))
    text = "".join(open(page, encoding="utf-8").read() for page in pages)
    tracked = subprocess.run(["git", "ls-files", "docs"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    files = [path for path in tracked if os.path.dirname(path) in ("docs", "docs/figures")]
    assert files, "no docs files found"
    unlinked = [path for path in files if os.path.basename(path) not in text]
    assert not unlinked, f"not linked from README.md or docs/*.md: {unlinked}"


def _anchors(path: str) -> set[str]:
    """GitHub's anchor of each heading in a markdown file."""
    found = set()
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.startswith("#"):
                title = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower())
                found.add(title.replace(" ", "-"))
    return found


def test_every_link_to_a_section_finds_its_heading():
    pages = ["README.md", "CHANGELOG.md"] + sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "docs", "*.md")))
    anchors = {os.path.basename(page): _anchors(os.path.join(ROOT, page)) for page in pages}
    broken = []
    for page in pages:
        with open(os.path.join(ROOT, page), encoding="utf-8") as f:
            text = f.read()
        for target, anchor in re.findall(r"\]\(([\w./\-]*?)#([\w\-]+)\)", text):
            name = os.path.basename(target) or os.path.basename(page)
            if name in anchors and anchor not in anchors[name]:
                broken.append(f"{page}: {target}#{anchor}")
    assert not broken, broken
