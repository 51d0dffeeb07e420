"""Running one planned task: skipped when its outputs exist and match its fingerprint, else run and recorded.

``multilayer-skin batch run-task PLAN_DIR TASK_ID`` is what every farm task executes. A task's outputs are
written by the command into the plan directory; on success a record ``.done/<id>.json`` keeps the
fingerprint (hash of the command and its outputs), so a rerun of a finished task is a no-op and a changed
plan reruns what changed. A failed task leaves no record and can be retried alone.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path
from typing import Callable

from ..errors import InputError
from .manifest import Task

PLAN_FILE = "plan.json"
DONE_DIR = ".done"


def load_plan(plan_dir: str | Path) -> tuple[dict, list[Task]]:
    """(plan, tasks) of a plan directory written by ``batch plan``."""
    path = Path(plan_dir) / PLAN_FILE
    if not path.is_file():
        raise InputError(f"no {PLAN_FILE} here (run `multilayer-skin batch plan MANIFEST --out DIR` first)",
                         where=str(plan_dir))
    try:
        plan = json.loads(path.read_text())
        tasks = [Task(**{k: v for k, v in t.items() if k != "fingerprint"}) for t in plan["tasks"]]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise InputError(f"malformed {PLAN_FILE}: {exc}", where=str(path)) from None
    return plan, tasks


def is_done(plan_dir: Path, task: Task) -> bool:
    """Finished with this fingerprint and every output still there."""
    rec = plan_dir / DONE_DIR / f"{task.id}.json"
    if not rec.is_file():
        return False
    try:
        done = json.loads(rec.read_text())
    except json.JSONDecodeError:
        return False
    return done.get("fingerprint") == task.fingerprint and all((plan_dir / o).is_file() for o in task.outputs)


def run_task(plan_dir: str | Path, task_id: str, runner: Callable[[list[str]], int], force: bool = False) -> dict:
    """Run one task of a plan in this process with ``runner`` (the CLI's ``main``: argv → exit status), or skip it
    when it is done; returns its record."""
    root = Path(plan_dir).resolve()
    _, tasks = load_plan(root)
    by_id = {t.id: t for t in tasks}
    if task_id not in by_id:
        raise InputError(f"no task {task_id!r} in this plan ({len(tasks)} tasks)", where=str(root))
    task = by_id[task_id]
    if not force and is_done(root, task):
        return {"id": task.id, "status": "skipped", "reason": "outputs exist with this fingerprint"}
    for out in task.outputs + ([task.stdout] if task.stdout else []):
        (root / out).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    buf = io.StringIO()
    cwd = os.getcwd()
    os.chdir(root)  # the task's paths are relative to the plan directory
    try:
        with contextlib.redirect_stdout(buf):
            code = runner(list(task.argv))
    finally:
        os.chdir(cwd)
    if code != 0:
        raise InputError(f"task {task.id} failed (exit {code}): multilayer-skin {' '.join(task.argv)}",
                         where="batch run-task")
    if task.stdout:
        tmp = root / (task.stdout + ".tmp")
        tmp.write_text(buf.getvalue())
        tmp.replace(root / task.stdout)  # atomic: a half-written output never looks finished
    else:
        sys.stdout.write(buf.getvalue())
    missing = [o for o in task.outputs if not (root / o).is_file()]
    if missing:
        raise InputError(f"task {task.id} finished but did not write {missing}", where="batch run-task")
    record = {"id": task.id, "status": "done", "fingerprint": task.fingerprint, "seconds": time.perf_counter() - t0}
    (root / DONE_DIR).mkdir(exist_ok=True)
    (root / DONE_DIR / f"{task.id}.json").write_text(json.dumps(record))
    return record
