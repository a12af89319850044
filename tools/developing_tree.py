"""Bring the line counts of the module tree in ``docs/developing.md`` up to date.

Run ``python tools/developing_tree.py`` after a change to the package; the tree's modules
are checked against the package by ``tests/test_layout.py``. New modules are not added:
write their line with a description by hand (the count is filled in here).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "developing.md"
LINE = re.compile(r"^( *)(\S+\.py)( +)(\d+)(?=  |$)")


def update(text: str) -> str:
    out, stack, inside = [], [], False
    for line in text.splitlines(keepends=True):
        bare = line.rstrip("\n")
        depth = (len(bare) - len(bare.lstrip(" "))) // 2
        name = bare.split()[0] if bare.split() else ""
        if depth == 0 and name:
            inside = name == "liesub_addon/"
            stack = ["liesub_addon"] if inside else []
        elif inside and name and depth <= len(stack):
            stack = stack[:depth]
            if name.endswith("/"):
                stack.append(name.rstrip("/"))
            match = LINE.match(bare)
            path = ROOT.joinpath(*stack, name)
            if match and path.is_file():
                n = len(path.read_text(encoding="utf-8").splitlines())
                width = len(match.group(0)) - len(match.group(1)) - len(name)
                line = (match.group(1) + name + str(n).rjust(width)
                        + line[len(match.group(0)):])
        out.append(line)
    return "".join(out)


if __name__ == "__main__":
    DOC.write_text(update(DOC.read_text(encoding="utf-8")), encoding="utf-8")
    sys.exit(0)
