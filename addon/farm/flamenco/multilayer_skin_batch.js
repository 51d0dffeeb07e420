// SPDX-License-Identifier: GPL-3.0-or-later
// Flamenco custom job type: a Multilayer Skin batch plan as Flamenco tasks.
//
// Install: copy this file into the `scripts/` folder next to flamenco-manager and restart the Manager.
// Submit: `multilayer-skin batch plan MANIFEST.toml --out DIR --format flamenco` writes DIR/flamenco_job.json
// (the settings below, filled from the plan); submit it through the Manager's API or a client add-on.
// Each task runs `multilayer-skin batch run-task DIR TASK_ID` (a finished task is skipped, so a requeued
// task is safe); the last task merges the results (`multilayer-skin batch merge DIR`).

const JOB_TYPE = {
  label: "Multilayer Skin batch",
  description: "Bakes, comparison renders and chunked Monte Carlo references from a multilayer-skin plan",
  settings: [
    { key: "plan_dir", type: "string", subtype: "dir_path", required: true,
      description: "Plan directory written by `multilayer-skin batch plan` (shared storage)" },
    { key: "task_ids", type: "string", required: true,
      description: "Comma-separated task ids of the plan (batch plan --format flamenco fills this in)" },
    { key: "command", type: "string", default: "multilayer-skin", required: true,
      description: "The multilayer-skin command on the Workers" },
  ],
};

function runTaskCommand(settings, args) {
  return author.Command("exec", { exe: settings.command, args: args });
}

function compileJob(job) {
  const settings = job.settings;
  const ids = settings.task_ids.split(",").map((s) => s.trim()).filter((s) => s.length > 0);
  if (ids.length === 0) {
    throw "task_ids is empty: plan the batch first (multilayer-skin batch plan … --format flamenco)";
  }
  const work = [];
  for (const id of ids) {
    const task = author.Task(`run ${id}`, "misc");
    task.addCommand(runTaskCommand(settings, ["batch", "run-task", settings.plan_dir, id]));
    job.addTask(task);
    work.push(task);
  }
  const merge = author.Task("merge", "misc");
  merge.addCommand(runTaskCommand(settings, ["batch", "merge", settings.plan_dir]));
  for (const task of work) {
    merge.addDependency(task);
  }
  job.addTask(merge);
}
