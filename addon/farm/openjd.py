"""A plan as an Open Job Description job template (``jobtemplate-2023-09``, what AWS Deadline Cloud runs).

One step per job kind, whose tasks are the plan's task ids (a STRING task parameter), each running
``multilayer-skin batch run-task PLAN_DIR TASK_ID``; a final ``merge`` step depends on all of them. Two job
parameters: ``PlanDir`` (where the plan lives on the workers; map it with the farm's path mapping) and
``MlsCommand`` (the command on the workers' PATH, or ``blender -b -c multilayer_skin``'s equivalent).
Validated with ``openjd-model`` and run with ``openjd run`` in the tests.
"""

from __future__ import annotations

from .manifest import Task

KIND_ORDER = ("bake", "reference", "accuracy", "render")


def job_template(name: str, tasks: list[Task], command: str = "multilayer-skin") -> dict:
    """The job template (a dict, written as JSON into the plan directory) for ``tasks``."""
    run = {"command": "{{Param.MlsCommand}}", "args": ["batch", "run-task", "{{Param.PlanDir}}", "{{Task.Param.TaskId}}"]}
    steps = []
    for kind in KIND_ORDER:
        ids = [t.id for t in tasks if t.kind == kind]
        if not ids:
            continue
        steps.append({
            "name": kind,
            "parameterSpace": {"taskParameterDefinitions": [{"name": "TaskId", "type": "STRING", "range": ids}]},
            "script": {"actions": {"onRun": dict(run)}},
        })
    steps.append({
        "name": "merge",
        "dependencies": [{"dependsOn": s["name"]} for s in steps],
        "script": {"actions": {"onRun": {"command": "{{Param.MlsCommand}}",
                                         "args": ["batch", "merge", "{{Param.PlanDir}}"]}}},
    })
    return {
        "specificationVersion": "jobtemplate-2023-09",
        "name": f"Multilayer Skin batch {name}"[:128],
        "parameterDefinitions": [
            {"name": "PlanDir", "type": "PATH", "objectType": "DIRECTORY", "dataFlow": "INOUT", "default": ".",
             "description": "The plan directory written by `multilayer-skin batch plan` (shared storage); "
                            "by default the template's own folder."},
            {"name": "MlsCommand", "type": "STRING", "default": command,
             "description": "The multilayer-skin command on the workers."},
        ],
        "steps": steps,
    }
