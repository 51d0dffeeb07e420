"""Render Comparison operator: runs the render job in a background Blender process (Blender only).

The job builds its own scene, so it runs in a separate process (``blender -b -c multilayer_skin render …``
inside Blender, ``python -m multilayer_skin render …`` with pip bpy): the open file is never touched. The
operator is modal: progress from the job's stderr goes to the status bar and the progress cursor, Esc cancels
(kills the process), and a report says where the frames are when it finishes.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile

import bpy

from ..addon.blender.props import active_material, poll_skin_material

_PROGRESS = re.compile(r"\[(\d+)/(\d+)\] (.*)")


def job_command(settings, out_dir: str, resolution=None, samples=None) -> list[str]:
    """Command line of the render job for these settings."""
    args = ["render", "--out", out_dir]
    if settings.preset:
        args += ["--preset", settings.preset]
    for key, flag in (("melanin", "--melanin"), ("melanin_blend", "--melanin-blend"), ("hemoglobin", "--hemoglobin"),
                      ("oxygenation", "--oxygenation"), ("epidermis_mm", "--epidermis-mm"), ("eta", "--eta"),
                      ("anisotropy", "--anisotropy")):
        args += [flag, repr(float(getattr(settings, key)))]
    if resolution:
        args += ["--resolution", str(resolution[0]), str(resolution[1])]
    if samples:
        args += ["--samples", str(samples)]
    binary = bpy.app.binary_path
    if binary and os.path.basename(binary).lower().startswith("blender"):
        return [binary, "-b", "-c", "multilayer_skin", *args]
    return [sys.executable, "-m", "multilayer_skin", *args]


class MLS_OT_render_comparison(bpy.types.Operator):
    """Render BRDF / dipole / multipole / layered reference / default frames of this skin, with metrics"""

    bl_idname = "multilayer_skin.render_comparison"
    bl_label = "Render Comparison"
    bl_options = {"REGISTER"}

    directory: bpy.props.StringProperty(name="Output Folder", subtype="DIR_PATH", default="")

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def execute(self, context):
        mat = active_material(context)
        out = bpy.path.abspath(self.directory) if self.directory else tempfile.mkdtemp(prefix="multilayer_skin_")
        from ..addon.blender.render_job import check_output_dir
        from ..addon.errors import InputError

        try:
            check_output_dir(out)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._out = out
        self._proc = subprocess.Popen(job_command(mat.multilayer_skin, out), stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True, bufsize=1)
        os.set_blocking(self._proc.stderr.fileno(), False)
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
        wm.progress_end()
        context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type == "ESC":
            self._proc.kill()
            self._finish(context)
            self.report({"WARNING"}, "Render comparison cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            chunk = self._proc.stderr.read() or ""
        except (BlockingIOError, TypeError):
            chunk = ""
        for line in chunk.splitlines():
            self._tail = (self._tail + [line])[-20:]
            m = _PROGRESS.search(line)
            if m:
                done, total = int(m.group(1)), int(m.group(2))
                context.window_manager.progress_update(int(100 * done / total))
                context.workspace.status_text_set(f"Multilayer Skin: {m.group(3)}")
        if self._proc.poll() is None:
            return {"PASS_THROUGH"}
        self._finish(context)
        if self._proc.returncode != 0:
            self.report({"ERROR"}, "Render comparison failed: " + " | ".join(self._tail[-3:]))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Comparison frames and report in {self._out}")
        return {"FINISHED"}


CLASSES = (MLS_OT_render_comparison,)
