"""The repository is self-contained: no tracked file cites a path outside it.

A clone is all a user (or CI) has, so a citation of the project's design notes kept beside
the repository, an absolute path of a developer's machine, or a relative path that climbs
out of the repository points at nothing there. The facts such citations stood for live in
``docs/paper-notes.md``. Scanned: every git-tracked file that decodes as UTF-8 text
(binary files such as the PNGs are skipped and counted), and every tracked symbolic link's
target. The patterns are spelled in pieces below so this file does not match itself.
"""

import os
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: The folder of shared notes beside the repository, at the start of a path.
SHARED = re.compile(r"(?<![\w./-])shar" r"ed/")
#: Absolute paths of a machine: the workplace, home folders.
ABSOLUTE = re.compile(r"(?<![\w.~:/-])/(?:w" r"ork|ho" r"me|ro" r"ot|Us" r"ers)/")
#: The design notes by name, cited where no tracked file has that name.
NOTES_NAME = "DES" "IGN.md"
NOTES = re.compile(r"\b" + re.escape(NOTES_NAME) + r"\b")
#: A relative path starting with one or more parent steps.
PARENT = re.compile(r"(?<![\w.])((?:\.\./)+)[\w.-]*")


def _tracked() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [name for name in out.decode().split("\0") if name]


def _leaves(file: str, steps: str) -> bool:
    """A relative path of ``steps`` parent steps, read from ``file``'s own folder, ends
    outside the repository."""
    depth = len(Path(file).parent.parts)
    return steps.count("../") > depth


def _problems(name: str, text: str) -> list[str]:
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        why = []
        if SHARED.search(line):
            why.append("cites the shared notes folder")
        if ABSOLUTE.search(line):
            why.append("an absolute path of a machine")
        if NOTES.search(line) and not any(Path(f).name == NOTES_NAME for f in _TRACKED):
            why.append("cites design notes the repository does not hold")
        if any(_leaves(name, m.group(1)) for m in PARENT.finditer(line)):
            why.append("a relative path that leaves the repository")
        found += [f"{name}:{number}: {w}: {line.strip()[:120]}" for w in why]
    return found


_TRACKED = _tracked()


def test_no_tracked_file_cites_a_path_outside_the_repository():
    problems, scanned, binary = [], 0, []
    for name in _TRACKED:
        path = ROOT / name
        if path.is_symlink():
            target = (path.parent / os.readlink(path)).resolve()
            if ROOT not in target.parents and target != ROOT:
                problems.append(f"{name}: symbolic link to {os.readlink(path)} outside the repository")
            continue
        if not path.is_file():
            continue  # deleted in the work tree, not yet committed
        data = path.read_bytes()
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            binary.append(name)
            continue
        if "\0" in text:
            binary.append(name)
            continue
        scanned += 1
        problems += _problems(name, text)
    print(f"scanned {scanned} text files; skipped {len(binary)} binary: {', '.join(binary)}")
    assert scanned >= 100, f"only {scanned} text files scanned: is this a git checkout?"
    assert not problems, "paths outside the repository:\n" + "\n".join(problems)


def test_the_scanner_finds_each_kind_of_outside_path():
    """Hand-made lines, one per kind, each named with its file and line; and the lines
    that only look like one (a parent step that stays inside, an ellipsis, a URL) pass."""
    bad = ["see " + "shar" "ed/" "DES" "IGN.md",
           "notes in " + "/wo" "rk/shared/x.txt",
           "as " + "DES" "IGN.md says",
           'open("' + "../" * 3 + 'elsewhere.csv")']
    for line in bad:
        found = _problems("tests/fake.py", "ok\n" + line + "\n")
        assert found and all(f.startswith("tests/fake.py:2: ") for f in found), (line, found)
    good = ['cache.put_json("things", "../escape", {})',  # from tests/: still inside
            "``<Real start=.../>``", "https://example.org/work/notes", "docs/paper-notes.md#fig7-corners"]
    for line in good:
        assert _problems("tests/fake.py", line) == [], line
