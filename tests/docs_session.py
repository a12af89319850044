"""Run the code examples of one page of the manual, in order, in this process
(``tests/test_docs.py`` hands them over as a JSON list of steps).

Python blocks share one namespace, as in a session; each block's printed lines are compared
with its output block when it has one. Shell blocks run with bash in the current folder,
with this Python's ``bin`` first on ``PATH``. A failing step names its page and line.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import traceback
from pathlib import Path


def lines(text: str) -> list[str]:
    return [line.rstrip() for line in text.strip().split("\n")]


def main(plan: str) -> int:
    namespace = {"__name__": "__main__"}
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    for step in json.loads(Path(plan).read_text(encoding="utf-8")):
        where = step["where"]
        if step["kind"] == "file":
            Path(step["name"]).write_text(step["code"] + "\n", encoding="utf-8")
            continue
        if step["kind"] == "sh":
            proc = subprocess.run(["bash", "-c", step["code"]], env=env, capture_output=True,
                                  text=True)
            sys.stdout.write(proc.stdout)
            if proc.returncode != 0:
                print(f"{where}: the shell block exits {proc.returncode}\n{proc.stderr}",
                      file=sys.stderr)
                return 1
            continue
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):
                exec(compile(step["code"], where, "exec"), namespace)  # noqa: S102
        except BaseException:  # noqa: BLE001 - every failure of an example is reported
            print(f"{where}: the example fails\n{traceback.format_exc()}", file=sys.stderr)
            return 1
        sys.stdout.write(out.getvalue())
        if "output" in step and lines(out.getvalue()) != lines(step["output"]):
            print(f"{where}: the example prints\n{out.getvalue()}\nwhere the page shows\n"
                  f"{step['output']}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
