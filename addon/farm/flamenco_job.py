"""A plan as a Flamenco job: the custom job type (``flamenco/multilayer_skin_batch.js``) and its settings.

The job type's compiler makes one ``exec`` task per plan task (``multilayer-skin batch run-task DIR ID``) and a
merge task depending on all of them. Checked with node in the tests; not run on a real Flamenco Manager.
"""

from __future__ import annotations

from pathlib import Path

from .manifest import Task

JOB_TYPE_FILE = Path(__file__).resolve().parent / "flamenco" / "multilayer_skin_batch.js"


def flamenco_job(name: str, tasks: list[Task], plan_dir: str, command: str = "multilayer-skin") -> dict:
    """The job submission (type, priority, settings) for ``tasks`` planned in ``plan_dir``."""
    return {"name": f"Multilayer Skin batch {name}", "type": "multilayer-skin-batch", "priority": 50,
            "submitter_platform": "linux",
            "settings": {"plan_dir": plan_dir, "task_ids": ",".join(t.id for t in tasks), "command": command}}
