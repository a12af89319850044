"""The batch command's JSON report (schema ``liesub.batch``): its schema, the combined exit
code of a run's files, and writing it whole. No bpy (the farm merge writes it too)."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path


class BatchError(Exception):
    """A problem with the arguments, the files or the scene; ``code`` is the exit code (2:
    bad arguments, missing files or names; 1: a refinement or a save failed)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


#: Exit codes from the least to the most severe: the run's exit code is its files' worst.
SEVERITY = (0, 3, 1, 2)

BATCH_SCHEMA_VERSION = 1

#: The status and record of a file that was not run.
NOT_RUN = {"status": "not_run", "exit_code": None, "written": False, "error": None,
           "seconds": 0.0, "report": None}


def batch_schema(api) -> dict:
    """The schema of the JSON report (a JSON-schema subset; :data:`liesub_addon.api.
    REPORT_SCHEMA` for each file's refinement)."""
    file_schema = {
        "type": "object",
        "required": ["input", "output", "status", "exit_code", "written", "error", "seconds",
                     "report"],
        "additionalProperties": False,
        "properties": {
            "input": {"type": "string"},
            "output": {"type": "string"},
            "status": {"enum": ["refined", "skipped", "nothing", "failed", "error",
                                "not_run"]},
            "exit_code": {"enum": [0, 1, 2, 3, None]},
            "written": {"type": "boolean"},
            "error": {"type": ["string", "null"]},
            "seconds": {"type": "number", "minimum": 0},
            "report": {"anyOf": [{"type": "null"}, api.REPORT_SCHEMA]},
        },
    }
    return {
        "type": "object",
        "required": ["schema", "version", "exit_code", "error", "options", "files_done",
                     "files_total", "seconds", "files"],
        "additionalProperties": False,
        "properties": {
            "schema": {"enum": ["liesub.batch"]},
            "version": {"enum": [BATCH_SCHEMA_VERSION]},
            "exit_code": {"enum": [0, 1, 2, 3]},
            "error": {"type": ["string", "null"]},
            "options": {"anyOf": [{"type": "null"},
                                  api.REPORT_SCHEMA["properties"]["options"]]},
            "files_done": {"type": "integer", "minimum": 0},
            "files_total": {"type": "integer", "minimum": 0},
            "seconds": {"type": "number", "minimum": 0},
            "files": {"type": "array", "items": file_schema},
        },
    }


def worst_code(records) -> int:
    """The exit code of a run: the most severe (:data:`SEVERITY`) of its files' codes."""
    return max((r["exit_code"] for r in records if r["exit_code"] is not None),
               key=SEVERITY.index, default=0)


def run_report(code, error, options, done, total, seconds, files) -> dict:
    """The JSON report of a run (:func:`batch_schema`); ``seconds`` the run's time."""
    return {"schema": "liesub.batch", "version": BATCH_SCHEMA_VERSION, "exit_code": code,
            "error": error, "options": options, "files_done": done, "files_total": total,
            "seconds": seconds, "files": files}


def since(start: float) -> float:
    """Seconds since ``start`` (a ``time.perf_counter()``)."""
    return time.perf_counter() - start


def stdout_to_stderr() -> int:
    """Send everything written to stdout (Blender's own messages included, which it writes
    to file descriptor 1) to stderr; returns a descriptor of the real stdout."""
    sys.stdout.flush()
    real = os.dup(1)
    os.dup2(2, 1)
    return real


def write_report(target: str, report: dict, stdout_fd: int | None = None):
    """Write the report to a file (replaced whole) or, ``"-"``, to ``stdout_fd``."""
    text = json.dumps(report, indent=2) + "\n"
    if target == "-":
        sys.stdout.flush()
        with os.fdopen(stdout_fd if stdout_fd is not None else os.dup(1), "w") as out:
            out.write(text)
        return
    path = Path(target).resolve()
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
