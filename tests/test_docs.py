"""Every code example of the manual (``docs/*.md``) and of ``README.md`` runs, and says what it
prints.

A fenced block of code (``python``, ``sh``, ``bash``, ``console``, ``shell``) carries a marker on
the line before its fence, an HTML comment that the rendered page does not show:

- ``<!-- test: python -->``: run, in order, in one Python process per page (the blocks of a
  page share their names, as in a session), with bpy importable;
- ``<!-- test: python before -->``: the same, run before the page's other blocks (a scene the
  task on top of the page works on, shown below it);
- ``<!-- test: python file=NAME -->``: written to ``NAME`` in the page's folder before
  anything runs, for the page's shell blocks to run;
- ``<!-- test: sh -->``: run by bash in the page's folder (a fresh temporary folder), with
  this Python first on ``PATH`` and the checkout on ``PYTHONPATH``; it must exit 0;
- ``<!-- test: same-as PAGE -->``: the same code stands in a block of ``docs/PAGE`` that runs;
- ``<!-- test: skip REASON -->``: not run, for the reason given (a Blender binary, a build
  that takes minutes).

A ``text`` block marked ``<!-- test: output -->`` right after a Python block is what that
block prints, line by line. A code block without a marker fails the test, so no example
goes unrun without a reason written beside it.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CODE = {"python", "py", "sh", "bash", "console", "shell"}
FENCE = re.compile(r"^(?P<indent> *)```(?P<lang>[\w+-]*)[^\n]*$")
MARKER = re.compile(r"^ *<!-- test: (?P<kind>[\w-]+)(?: (?P<args>.*?))? -->$")
RUNNER = Path(__file__).with_name("docs_session.py")


def pages() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def blocks(path: Path) -> list[dict]:
    """The fenced blocks of a page: language, marker (kind, args), code, line of the fence."""
    lines = path.read_text(encoding="utf-8").split("\n")
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, start = len(m.group("indent")), i
        j = i + 1
        while j < len(lines) and lines[j].strip() != "```":
            j += 1
        code = "\n".join(line[indent:] for line in lines[start + 1:j])
        k = start - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        marker = MARKER.match(lines[k]) if k >= 0 and k >= start - 2 else None
        out.append({"lang": m.group("lang"), "line": start + 1, "code": code,
                    "kind": marker and marker.group("kind"),
                    "args": (marker and marker.group("args")) or ""})
        i = j + 1
    return out


def steps(path: Path, root: Path = REPO) -> list[dict]:
    """The runnable steps of a page, in the order they run; checks the markers."""
    name = path.relative_to(root).as_posix()
    found = blocks(path)
    first, rest = [], []
    for n, block in enumerate(found):
        where = f"{name}:{block['line']}"
        kind, args, lang = block["kind"], block["args"], block["lang"]
        if kind is None:
            assert lang not in CODE, (
                f"{where}: a {lang} block without a '<!-- test: ... -->' marker: mark it "
                f"python / sh (it runs), same-as PAGE or skip REASON")
            continue
        if kind == "skip":
            assert args.strip(), f"{where}: 'test: skip' needs its reason"
            continue
        if kind == "output":
            assert lang == "text", f"{where}: an output block is a text block"
            before = found[n - 1] if n else None
            assert before and before["kind"] == "python" and not before["args"], (
                f"{where}: an output block follows a python block that runs")
            continue
        if kind == "same-as":
            other = REPO / "docs" / args.strip()
            assert other.is_file(), f"{where}: no page docs/{args.strip()}"
            ran = [b["code"] for b in blocks(other) if b["kind"] in ("python", "sh")]
            assert block["code"] in ran, f"{where}: not a runnable block of docs/{args}"
            continue
        assert kind in ("python", "sh"), f"{where}: unknown marker 'test: {kind}'"
        step = {"kind": kind, "where": where, "code": block["code"]}
        if kind == "python":
            assert lang in ("python", "py"), f"{where}: a python marker on a {lang} block"
            nxt = found[n + 1] if n + 1 < len(found) else None
            if nxt and nxt["kind"] == "output":
                step["output"] = nxt["code"]
            if args.startswith("file="):
                step = {"kind": "file", "where": where, "code": block["code"],
                        "name": args[len("file="):].strip()}
            elif args.strip() not in ("", "before"):
                raise AssertionError(f"{where}: unknown python marker argument {args!r}")
        (first if args.strip() == "before" or step["kind"] == "file" else rest).append(step)
    return first + rest


@pytest.mark.parametrize("path", pages(), ids=lambda p: p.relative_to(REPO).as_posix())
def test_examples_run(path, tmp_path):
    todo = steps(path)
    if not todo:
        return  # a page without code examples has nothing to run (its markers are checked)
    plan = tmp_path / "steps.json"
    plan.write_text(json.dumps(todo), encoding="utf-8")
    work = tmp_path / "work"
    work.mkdir()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    proc = subprocess.run([sys.executable, str(RUNNER), str(plan)], cwd=work, env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 0, f"{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"


def test_every_page_is_checked():
    """The markers are read on the pages of the manual, the README among them, and the
    test sees the examples it must run (a marker that the parser missed would pass
    silently)."""
    names = {p.name for p in pages()}
    assert {"README.md", "index.md", "refining.md", "batch.md", "api.md"} <= names
    kinds = [s["kind"] for p in pages() for s in steps(p)]
    assert kinds.count("python") >= 8 and kinds.count("sh") >= 2 and "file" in kinds


def test_unmarked_block_is_refused(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# A page\n\n```python\nprint(1)\n```\n", encoding="utf-8")
    with pytest.raises(AssertionError, match="without a"):
        steps(page, root=tmp_path)


def test_output_is_compared(tmp_path):
    """A block whose printed lines differ from its output block fails the page."""
    plan = tmp_path / "steps.json"
    plan.write_text(json.dumps([{"kind": "python", "where": "page.md:3",
                                 "code": "print(6 * 7)", "output": "41"}]), encoding="utf-8")
    proc = subprocess.run([sys.executable, str(RUNNER), str(plan)], cwd=tmp_path,
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "page.md:3" in proc.stderr and "42" in proc.stderr
