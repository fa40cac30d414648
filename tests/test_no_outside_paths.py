"""No file of the repository names a path outside it: the project stands on its own."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis", "build",
             "dist", "sweep-out", "sweeps", "example-out"}
TEXT = {".py", ".md", ".toml", ".txt", ".cfg", ".ini", ".yml", ".yaml", ".json", ".urdf", ".sh",
        ".csv", ""}
# written in pieces so that this file does not name them itself
OUTSIDE = ["../" + "shared", "/" + "work/", "shared/" + "paper", "/" + "tmp/", "/" + "home/"]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def repo_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout
        files = [ROOT / line for line in out.splitlines() if line]
    except (OSError, subprocess.CalledProcessError):   # not a git checkout: walk the tree
        files = [p for p in ROOT.rglob("*") if p.is_file()]
    return [p for p in files if p.is_file() and p.suffix in TEXT
            and not SKIP_DIRS & set(p.relative_to(ROOT).parts)]


def test_no_file_names_a_path_outside_the_repository():
    names = {p.name for p in repo_files()}
    bad = []
    for path in repo_files():
        text = path.read_text(errors="replace")
        rel = path.relative_to(ROOT)
        for pattern in OUTSIDE:
            if pattern in text:
                bad.append(f"{rel}: {pattern!r}")
        if "DESIGN" + ".md" in text and "DESIGN" + ".md" not in names:
            bad.append(f"{rel}: names DESIGN.md, which is not in the repository")
        if path.suffix == ".md":
            for link in LINK.findall(text):
                if "://" in link or link.startswith("#") or link.startswith("mailto:"):
                    continue
                target = (path.parent / link.split("#")[0]).resolve()
                if ROOT.resolve() not in [target, *target.parents]:
                    bad.append(f"{rel}: link {link!r} leaves the repository")
    assert not bad, "\n".join(bad)


def test_the_design_document_is_in_the_repository():
    assert (ROOT / "docs" / "DESIGN.md").is_file()
