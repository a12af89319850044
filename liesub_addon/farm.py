"""The batch command on a farm: an Open Job Description job bundle (``--openjd DIR``), the
same chunks as plain command lines (``--commands FILE``), and the merge of the tasks'
reports into one batch report (``--merge``). No bpy: nothing here opens a .blend file.

A job runs the input files in chunks of ``ChunkSize`` files, one Blender start per chunk.
Each chunk is one run of ``batch.py`` (``blender -b --python batch.py -- ...``) with
``--chunk FIRST-LAST``: it runs every file of the chunk (as ``--keep-going``), writes each
file's output whole and its report to ``OUTPUT/liesub-tasks/files-FIRST-LAST.json``, and
exits 0 once that report is written (2 for bad arguments or missing inputs). The merge
step, which depends on every chunk, writes the batch report (schema ``liesub.batch``, as
a local run's) and exits with its code: 1 or 2 fail the job and the failing files are
named in the report; 3 (skipped items) is a warning and exits 0.

The bundle (Deadline Cloud's job bundle layout): ``template.yaml`` (specification
``jobtemplate-2023-09`` with the ``TASK_CHUNKING`` extension: the files are the indices of
a ``CHUNK[INT]`` task parameter, the list of their names relative to ``InputFolder`` is an
embedded file), ``parameter_values.yaml``, ``job_params.json`` (for ``openjd run
--job-param file://...``) and, when the inputs were given as files, ``asset_references.
yaml``. Every path the job reads or writes is a PATH job parameter, so path mapping and job
attachments apply.
"""

from __future__ import annotations

import json
import os
import shlex
from dataclasses import dataclass
from pathlib import Path

from .batch_report import NOT_RUN, BatchError, run_report, worst_code

SPECIFICATION = "jobtemplate-2023-09"
#: The folder of the tasks' reports, inside the output folder.
TASKS_DIR = "liesub-tasks"
#: Deadline Cloud's largest chunk (``defaultTaskCount``).
MAX_CHUNK = 150
#: Open Job Description's longest job parameter string (the flags).
MAX_FLAGS = 1024
BUNDLE_FILES = ("template.yaml", "parameter_values.yaml", "job_params.json",
                "asset_references.yaml")


@dataclass
class FarmJob:
    """What a bundle or a command list runs: ``inputs`` (resolved paths, in order) under
    ``input_folder``; ``folder_given``: the inputs are one folder's .blend files (the job
    reads the folder) rather than files named one by one."""

    inputs: list[Path]
    input_folder: Path
    folder_given: bool
    output_dir: Path
    report: Path
    flags: list[str]
    chunk_size: int
    blender: str
    batch_script: Path

    def names(self) -> list[str]:
        """The inputs relative to the input folder, with forward slashes."""
        return [p.relative_to(self.input_folder).as_posix() for p in self.inputs]

    def chunks(self) -> list[tuple[int, int]]:
        """``(first, last)`` index of each chunk (both included)."""
        n, size = len(self.inputs), self.chunk_size
        return [(a, min(a + size, n) - 1) for a in range(0, n, size)]


def input_folder(inputs: list[Path], folder: Path | None) -> Path:
    """The folder a job's inputs are named from: the folder given, else the deepest folder
    that holds them all."""
    if folder is not None:
        return folder
    try:
        return Path(os.path.commonpath([str(p.parent) for p in inputs]))
    except ValueError as err:  # different drives
        raise BatchError(f"the inputs have no common folder: {err}") from err


def check_job(job: FarmJob, bundle: bool = True) -> None:
    """Refuse (exit 2) what would make a job that cannot run as asked (``bundle``: an
    Open Job Description bundle, whose chunks Deadline Cloud limits)."""
    if job.chunk_size < 1:
        raise BatchError(f"--chunk-size must be 1 or more, got {job.chunk_size}")
    if bundle and job.chunk_size > MAX_CHUNK:
        raise BatchError(f"--chunk-size must be at most {MAX_CHUNK} (Deadline Cloud's largest "
                         f"chunk), got {job.chunk_size}")
    if not job.inputs:
        raise BatchError("no input files")
    out, folder = job.output_dir, job.input_folder
    if out == folder or folder in out.parents:
        raise BatchError(f"--output-dir {out} is inside the input folder {folder}: a job's "
                         "output folder must be outside its inputs' folder")
    if out in folder.parents:
        raise BatchError(f"the input folder {folder} is inside --output-dir {out}: a job's "
                         "inputs must be outside its output folder")
    text = shlex.join(job.flags)
    if len(text) > MAX_FLAGS:
        raise BatchError(f"the selection and option flags are {len(text)} characters long; "
                         f"a job parameter holds at most {MAX_FLAGS} (use patterns or "
                         "--collection)")
    if not job.blender:
        raise BatchError("--blender must name the Blender executable")


def check_target(path: Path, force: bool, what: str) -> None:
    """Refuse (exit 2) a bundle folder that exists and is not empty, or a command file that
    exists, unless ``force``; and a bundle folder that is a file."""
    if what == "--openjd":
        if path.exists() and not path.is_dir():
            raise BatchError(f"--openjd {path} is a file, not a folder")
        if path.is_dir() and any(path.iterdir()) and not force:
            raise BatchError(f"--openjd {path} exists and is not empty (--force writes the "
                             "bundle's files into it)")
    else:
        for file in (path, merge_file(path)):
            if file.is_dir():
                raise BatchError(f"--commands: {file} is a folder")
            if file.exists() and not force:
                raise BatchError(f"--commands: {file} exists (--force replaces it)")


# --------------------------------------------------------------------------- the bundle
def _names_data(names: list[str]) -> str:
    """The embedded file of input names: a JSON list, one name a line, with the braces of
    names escaped (``{{`` would start a format string in the template)."""
    lines = [json.dumps(n).replace("{", "\\u007b").replace("}", "\\u007d") for n in names]
    return "[\n" + ",\n".join(lines) + "\n]\n"


def _task_args(script_args: list[str]) -> list[str]:
    return ["-b", "--python", "{{Param.BatchScript}}", "--", *script_args]


def template(job: FarmJob) -> dict:
    """The job template (a dict; :func:`to_yaml` writes it)."""
    files = [{"name": "Files", "type": "TEXT", "data": _names_data(job.names())}]
    common = ["--files-from", "{{Task.File.Files}}", "--input-folder", "{{Param.InputFolder}}",
              "--output-dir", "{{Param.OutputFolder}}"]
    flags = ["--flags", "{{Param.Flags}}"]

    def path(name, kind, flow, default, label, text):
        control = {"DIRECTORY": "CHOOSE_DIRECTORY", "FILE": "CHOOSE_INPUT_FILE"}[kind]
        if kind == "FILE" and flow == "OUT":
            control = "CHOOSE_OUTPUT_FILE"
        return {"name": name, "type": "PATH", "objectType": kind, "dataFlow": flow,
                "default": str(default), "description": text,
                "userInterface": {"control": control, "label": label}}

    return {
        "specificationVersion": SPECIFICATION,
        "extensions": ["TASK_CHUNKING"],
        "name": f"LieSub batch ({len(job.inputs)} files)",
        "description": "Refines (or fits, restores, freezes) the chosen items of each input "
                       ".blend file with LieSub and saves it to the output folder; the "
                       "Merge step writes the batch report.",
        "parameterDefinitions": [
            path("InputFolder", "DIRECTORY", "IN" if job.folder_given else "NONE",
                 job.input_folder, "Input folder",
                 "The folder the input files are named from."),
            path("OutputFolder", "DIRECTORY", "OUT", job.output_dir, "Output folder",
                 "Each input is saved here under its own name."),
            path("ReportFile", "FILE", "OUT", job.report, "Report",
                 "The batch report (JSON, schema liesub.batch)."),
            {"name": "BlenderExecutable", "type": "STRING", "default": job.blender,
             "minLength": 1, "description": "Blender on the worker (a name found on its "
                                            "PATH, or a full path).",
             "userInterface": {"control": "LINE_EDIT", "label": "Blender executable"}},
            path("BatchScript", "FILE", "NONE", job.batch_script, "batch.py",
                 "LieSub's batch.py on the worker (inside the installed extension)."),
            {"name": "ChunkSize", "type": "INT", "default": job.chunk_size, "minValue": 1,
             "maxValue": MAX_CHUNK, "description": "Files per task (one Blender start each).",
             "userInterface": {"control": "SPIN_BOX", "label": "Files per task"}},
            {"name": "Flags", "type": "STRING", "default": shlex.join(job.flags),
             "maxLength": MAX_FLAGS, "description": "The batch command's selection and option "
                                                    "flags.",
             "userInterface": {"control": "LINE_EDIT", "label": "LieSub flags"}},
        ],
        "steps": [
            {"name": "Refine",
             "parameterSpace": {"taskParameterDefinitions": [{
                 "name": "File", "type": "CHUNK[INT]", "range": f"0-{len(job.inputs) - 1}",
                 "chunks": {"defaultTaskCount": "{{Param.ChunkSize}}",
                            "rangeConstraint": "CONTIGUOUS"}}]},
             "script": {"embeddedFiles": files, "actions": {"onRun": {
                 "command": "{{Param.BlenderExecutable}}",
                 "args": _task_args([*common, "--chunk", "{{Task.Param.File}}", *flags])}}}},
            {"name": "Merge",
             "dependencies": [{"dependsOn": "Refine"}],
             "script": {"embeddedFiles": files, "actions": {"onRun": {
                 "command": "{{Param.BlenderExecutable}}",
                 "args": _task_args(["--merge", *common, "--report", "{{Param.ReportFile}}",
                                     *flags])}}}},
        ],
    }


def parameter_values(job: FarmJob) -> dict:
    """The job parameters' values by name (``job_params.json``)."""
    return {"InputFolder": str(job.input_folder), "OutputFolder": str(job.output_dir),
            "ReportFile": str(job.report), "BlenderExecutable": job.blender,
            "BatchScript": str(job.batch_script), "ChunkSize": job.chunk_size,
            "Flags": shlex.join(job.flags)}


def asset_references(job: FarmJob) -> dict:
    """Deadline Cloud's asset references: the input files and the output folder."""
    return {"assetReferences": {
        "inputs": {"filenames": [str(p) for p in job.inputs], "directories": []},
        "outputs": {"directories": [str(job.output_dir)]},
        "referencedPaths": []}}


def to_yaml(value, indent: int = 0) -> str:
    """YAML for dicts, lists, strings, ints and bools: block collections, strings double
    quoted (JSON's escapes are YAML's), a string of lines as a literal block (its text is
    taken as written: no escapes are read in it)."""
    pad = " " * indent
    if isinstance(value, dict):
        out = []
        for key, item in value.items():
            if isinstance(item, dict | list) and item:
                out.append(f"{pad}{key}:\n{to_yaml(item, indent + 2)}")
            else:
                out.append(f"{pad}{key}: {_scalar(item, indent + 2)}")
        return "\n".join(out)
    out = []
    for item in value:
        text = to_yaml(item, indent + 2) if isinstance(item, dict | list) and item else (
            pad + "  " + _scalar(item, indent + 2))
        out.append(f"{pad}- {text[indent + 2:]}")
    return "\n".join(out)


def _scalar(value, indent: int) -> str:
    if isinstance(value, str) and value.endswith("\n") and "\n" in value[:-1]:
        pad = " " * indent
        return "|\n" + "".join(pad + line + "\n" for line in value[:-1].split("\n")).rstrip("\n")
    if isinstance(value, dict | list):
        return "{}" if isinstance(value, dict) else "[]"
    return json.dumps(value)


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_bundle(job: FarmJob, folder: Path) -> list[Path]:
    """Write the bundle's files into ``folder`` (created); returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    values = parameter_values(job)
    texts = {
        "template.yaml": to_yaml(template(job)) + "\n",
        "parameter_values.yaml": to_yaml({"parameterValues": [
            {"name": k, "value": v} for k, v in values.items()]}) + "\n",
        "job_params.json": json.dumps(values, indent=2) + "\n",
    }
    if not job.folder_given:
        texts["asset_references.yaml"] = to_yaml(asset_references(job)) + "\n"
    elif (folder / "asset_references.yaml").exists():
        (folder / "asset_references.yaml").unlink()  # an earlier bundle's, for other inputs
    for name, text in texts.items():
        _write(folder / name, text)
    return [folder / name for name in texts]


# --------------------------------------------------------------------------- command lines
def command_lines(job: FarmJob) -> tuple[list[str], str]:
    """One shell command line per chunk, and the merge's line (run it after them all)."""
    head = [job.blender, "-b", "--python", str(job.batch_script), "--"]
    out = ["--output-dir", str(job.output_dir)]
    lines = [shlex.join([*head, *map(str, job.inputs[a:b + 1]), *out, "--chunk", f"{a}-{b}",
                         *job.flags]) for a, b in job.chunks()]
    merge = shlex.join([*head, "--merge", *map(str, job.inputs), *out, "--report",
                        str(job.report), *job.flags])
    return lines, merge


def merge_file(path: Path) -> Path:
    """Where ``--commands FILE`` writes the merge's line: ``FILE``'s name with ``.merge``
    before its suffix (``jobs.txt``: ``jobs.merge.txt``)."""
    return path.with_name(f"{path.stem}.merge{path.suffix}")


def write_commands(job: FarmJob, path: Path) -> list[Path]:
    lines, merge = command_lines(job)
    _write(path, "\n".join(lines) + "\n")
    _write(merge_file(path), merge + "\n")
    return [path, merge_file(path)]


# --------------------------------------------------------------------------- tasks
def parse_chunk(text: str) -> tuple[int, int]:
    """``"FIRST-LAST"`` (or ``"N"``) as ``(first, last)``; BatchError when it is not one."""
    first, sep, last = text.strip().partition("-")
    try:
        a, b = int(first), int(last) if sep else int(first)
    except ValueError:
        raise BatchError(f"--chunk {text!r} must be FIRST-LAST (file indices)") from None
    if a < 0 or b < a:
        raise BatchError(f"--chunk {text!r} must be FIRST-LAST with 0 <= FIRST <= LAST")
    return a, b


def task_report(output_dir: Path, chunk: tuple[int, int]) -> Path:
    return output_dir / TASKS_DIR / f"files-{chunk[0]}-{chunk[1]}.json"


def read_files_from(path: Path, folder: Path | None) -> list[str]:
    """The input names of a ``--files-from`` file (a JSON list), joined to ``folder``."""
    try:
        names = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise BatchError(f"--files-from {path}: {err}") from err
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise BatchError(f"--files-from {path}: not a JSON list of file names")
    return [str(Path(folder) / n) if folder is not None else n for n in names]


# --------------------------------------------------------------------------- the merge
def merge(inputs: list[Path], output_dir: Path, seconds: float = 0.0) -> dict:
    """The batch report of a job from its tasks' reports in ``output_dir/liesub-tasks``:
    file ``k`` of ``inputs`` is the ``k - FIRST``-th file of ``files-FIRST-LAST.json``.
    Files no report has are ``not_run`` and, like reports that overlap, lie outside the
    inputs or disagree on the options, make the report's error (exit code 2)."""
    folder = output_dir / TASKS_DIR
    found: dict[int, tuple[str, dict]] = {}
    problems, options, total = [], {}, seconds
    for path in sorted(folder.glob("files-*.json")) if folder.is_dir() else []:
        try:
            chunk = parse_chunk(path.stem[len("files-"):])
            data = json.loads(path.read_text(encoding="utf-8"))
            records = data["files"]
        except (BatchError, OSError, ValueError, KeyError, TypeError) as err:
            problems.append(f"task report {path.name} cannot be read: {err}")
            continue
        if chunk[1] >= len(inputs) or len(records) != chunk[1] - chunk[0] + 1:
            problems.append(f"task report {path.name} does not fit the {len(inputs)} inputs "
                            f"(an earlier job's? remove {folder})")
            continue
        total += data.get("seconds", 0.0)
        if data.get("options") is not None:
            options.setdefault(json.dumps(data["options"], sort_keys=True), path.name)
        for k, record in enumerate(records, chunk[0]):
            if k in found:
                problems.append(f"{inputs[k].name} is in task reports {found[k][0]} and "
                                f"{path.name} (an earlier job's? remove {folder})")
            elif Path(record["input"]).name != inputs[k].name:
                problems.append(f"task report {path.name} has {record['input']} where "
                                f"{inputs[k]} was expected")
            found[k] = (path.name, record)
    if len(options) > 1:
        problems.append("task reports disagree on the options: " + ", ".join(options.values()))
    files, missing = [], []
    for k, src in enumerate(inputs):
        dst = str(output_dir / src.name)
        if k in found:
            files.append(found[k][1] | {"input": str(src), "output": dst})
        else:
            missing.append(src.name)
            files.append({"input": str(src), "output": dst, **NOT_RUN})
    if missing:
        problems.insert(0, f"no task report has {', '.join(missing)} (their tasks have not "
                           "run)")
    code = 2 if problems else worst_code(files)
    done = sum(f["status"] != "not_run" for f in files)
    opts = json.loads(next(iter(options))) if options else None
    return run_report(code, "; ".join(problems) or None, opts, done, len(inputs), total, files)


# --------------------------------------------------------------------------- the command
def job_from_args(args, files, batch_script: Path) -> FarmJob:
    """The job of the batch command's parsed arguments and planned ``[(input, output)]``
    files (one folder given: the job reads that folder), checked (:func:`check_job`)."""
    inputs = [src for src, _ in files]
    folders = [Path(p).resolve() for p in args.inputs if Path(p).is_dir()]
    one_folder = len(args.inputs) == 1 and len(folders) == 1
    out = Path(args.output_dir).resolve()
    job = FarmJob(
        inputs=inputs, input_folder=input_folder(inputs, folders[0] if one_folder else None),
        folder_given=one_folder, output_dir=out,
        report=Path(args.report).resolve() if args.report else out / "report.json",
        flags=args.given_flags, chunk_size=args.chunk_size, blender=args.blender,
        batch_script=batch_script)
    check_job(job, bundle=args.openjd is not None)
    return job


def write_job(args, job: FarmJob, say) -> int:
    """``--openjd DIR`` / ``--commands FILE``: every target checked, then written."""
    targets = [(flag, Path(value).resolve()) for flag, value in
               (("--openjd", args.openjd), ("--commands", args.commands)) if value]
    for flag, path in targets:
        check_target(path, args.force, flag)
    n, k = len(job.inputs), len(job.chunks())
    tasks = (f"{n} file{'s' * (n != 1)} in {k} task{'s' * (k != 1)} of up to "
             f"{job.chunk_size}")
    for flag, path in targets:
        written = (write_bundle if flag == "--openjd" else write_commands)(job, path)
        say(f"wrote {', '.join(str(p) for p in written)}: {tasks}")
    return 0


def merge_job(args, files, write_report, console) -> int:
    """``--merge``: write the batch report of a job from its tasks' reports (:func:`merge`)
    and return its exit code, but 0 for 3 (skipped items are warnings)."""
    out = Path(args.output_dir).resolve()
    target = Path(args.report).resolve() if args.report else out / "report.json"
    report = merge([src for src, _ in files], out)
    target.parent.mkdir(parents=True, exist_ok=True)
    write_report(str(target), report)
    for record in report["files"]:
        if record["error"]:
            console.error(record["error"])
        for item in (record["report"] or {}).get("items", []):
            if item.get("status") == "skipped":
                console.note(f"warning: {Path(record['input']).name}: skipped "
                             f"{item.get('label')}")
    if report["error"]:
        console.error(report["error"])
    console.say(f"{report['files_done']}/{report['files_total']} files done, exit code "
                f"{report['exit_code']}; wrote {target}")
    return 0 if report["exit_code"] == 3 else report["exit_code"]
