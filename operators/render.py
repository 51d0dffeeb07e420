"""Render Comparison operator: runs the render job in a background Blender process (Blender only).

The job builds its own scene, so it runs in a separate process (``blender -b -c multilayer_skin render …``
inside Blender, ``python -m multilayer_skin render …`` with pip bpy): the open file is never touched. The
operator is modal: progress from the job's stderr goes to the status bar and the progress cursor, Esc cancels
(kills the process), and a report says where the frames are when it finishes.
"""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import tempfile
import threading

import bpy

from ..addon.blender.props import active_material, poll_skin_material

_PROGRESS = re.compile(r"\[(\d+)/(\d+)\] (.*)")


def job_command(settings, out_dir: str, resolution=None, samples=None, working_space: str | None = None) -> list[str]:
    """Command line of the render job for these settings: every skin parameter the material has; a material baked
    for EEVEE (Render Engines Cycles + EEVEE or EEVEE) also gets the EEVEE frame of its bake."""
    from ..addon.blender.render_job import DEFAULT_MODELS

    args = ["render", "--out", out_dir]
    if getattr(settings, "engine", "CYCLES") != "CYCLES":
        args += ["--models", ",".join((*DEFAULT_MODELS, "eevee"))]
    if settings.preset:
        args += ["--preset", settings.preset]
    from ..addon.skin.parameters import SKIN_FLAGS

    for key, flag in SKIN_FLAGS.items():  # every skin parameter the CLI knows
        if key != "dermis_mm":
            args += [flag, repr(float(getattr(settings, key)))]
    args += ["--dermis-mm", "inf" if settings.dermis_semi_infinite else repr(float(settings.dermis_mm))]
    args += ["--roughness", repr(float(settings.roughness)), "--bake-model", settings.model]
    if working_space:
        args += ["--working-space", working_space]
    if resolution:
        args += ["--resolution", str(resolution[0]), str(resolution[1])]
    if samples:
        args += ["--samples", str(samples)]
    binary = bpy.app.binary_path
    if binary and os.path.basename(binary).lower().startswith("blender"):
        return [binary, "-b", "-c", "multilayer_skin", *args]
    return [sys.executable, "-m", "multilayer_skin", *args]


def job_environment() -> dict:
    """The job's environment: the user presets saved in Blender (the extension's user directory) are visible."""
    from ..addon.blender.material_bake import user_preset_dir

    return {**os.environ, "MULTILAYER_SKIN_PRESET_DIR": str(user_preset_dir())}


def _pump(stream, lines: queue.Queue) -> None:
    """Reader thread: a pipe is read portably (Windows has no non-blocking pipes on Python 3.11)."""
    for line in iter(stream.readline, ""):
        lines.put(line.rstrip("\n"))
    stream.close()


class MLS_OT_render_comparison(bpy.types.Operator):
    """Render BRDF / dipole / multipole / layered reference / default frames of this skin, with metrics"""

    bl_idname = "multilayer_skin.render_comparison"
    bl_label = "Render Comparison"
    bl_options = {"REGISTER"}

    directory: bpy.props.StringProperty(name="Output Folder", subtype="DIR_PATH", default="")

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def invoke(self, context, event):
        if not self.directory:  # let the user choose where the frames go
            context.window_manager.fileselect_add(self)
            return {"RUNNING_MODAL"}
        return self.execute(context)

    def execute(self, context):
        mat = active_material(context)
        out = bpy.path.abspath(self.directory) if self.directory else tempfile.mkdtemp(prefix="multilayer_skin_")
        from ..addon.blender.material_bake import source_of, working_space
        from ..addon.errors import InputError, check_output_dir

        if source_of(mat.multilayer_skin)[0] == "stack":
            self.report({"ERROR"}, f"preset '{mat.multilayer_skin.preset}' is a measured medium, not skin: the "
                                   "comparison renders skin parameters (apply a skin preset)")
            return {"CANCELLED"}
        try:
            check_output_dir(out)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._out = out
        self._proc = subprocess.Popen(job_command(mat.multilayer_skin, out, working_space=working_space()),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, bufsize=1,
                                      env=job_environment())
        self._lines: queue.Queue = queue.Queue()
        threading.Thread(target=_pump, args=(self._proc.stderr, self._lines), daemon=True).start()
        self._tail = []
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.modal_handler_add(self)
        self.report({"INFO"}, f"Rendering comparison frames into {out} (Esc cancels)")
        return {"RUNNING_MODAL"}

    def _finish(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)

    def cancel(self, context):
        """Blender calls this when the operator is stopped from outside (file load, quit): no orphan process."""
        if getattr(self, "_proc", None) is not None and self._proc.poll() is None:
            self._proc.kill()
        if getattr(self, "_timer", None) is not None:
            self._finish(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._proc.kill()
            self._finish(context)
            self.report({"WARNING"}, "Render comparison cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        lines = []
        while not self._lines.empty():
            lines.append(self._lines.get_nowait())
        for line in lines:
            self._tail = (self._tail + [line])[-20:]
            m = _PROGRESS.search(line)
            if m:
                done, total = int(m.group(1)), int(m.group(2))
                context.window_manager.progress_update(int(100 * done / total))
                context.workspace.status_text_set(f"Multilayer Skin: {m.group(3)}")
        if self._proc.poll() is None:
            return {"PASS_THROUGH"}
        self._proc.wait()
        while not self._lines.empty():  # what the job printed last (its error, if it failed)
            self._tail = (self._tail + [self._lines.get_nowait()])[-20:]
        self._finish(context)
        if self._proc.returncode != 0:
            self.report({"ERROR"}, "Render comparison failed: " + " | ".join(self._tail[-3:]))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Comparison frames and report in {self._out}")
        return {"FINISHED"}


CLASSES = (MLS_OT_render_comparison,)
