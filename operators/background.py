"""Modal polling of work running in the add-on's worker thread (Blender only).

An operator's ``invoke`` reads its inputs on the main thread, submits the computation
(:func:`addon.blender.background.run_in_background`) and calls :meth:`Background.begin`; a timer then
polls the future, shows progress, lets Esc cancel, and ``finish`` writes the result on the main thread —
so the whole operation is one undo step. ``execute`` stays synchronous for scripts and background mode.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future

import bpy


def interactive(context) -> bool:
    """True where a worker thread + modal timer makes sense (a window; not background mode)."""
    return not bpy.app.background and getattr(context, "window", None) is not None


class Background:
    """Mixin for ``bpy.types.Operator`` subclasses; subclasses define ``finish(context, material, result)``."""

    _future: Future | None = None
    _timer = None
    _cancel_event: threading.Event | None = None
    _progress: list | None = None
    _material: str = ""

    def begin(self, context, future: Future, what: str, material: str, cancel: threading.Event | None = None,
              progress: list | None = None):
        from ..addon.blender.background import mark_busy

        self._future, self._material, self._cancel_event, self._progress = future, material, cancel, progress
        mark_busy(material, what, progress, cancellable=True)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        if progress is not None:
            wm.progress_begin(0, 100)
        context.workspace.status_text_set(f"Multilayer Skin: {what} (Esc cancels)")
        return {"RUNNING_MODAL"}

    def _end(self, context):
        from ..addon.blender.background import mark_done
        from ..addon.blender.props import redraw_panels

        mark_done(self._material)
        redraw_panels()
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        if self._progress is not None:
            wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def cancel(self, context):
        """Esc, or Blender stopping the operator (file load, quit): the worker stops at its next check and its
        result is dropped; nothing was written."""
        if self._cancel_event is not None:
            self._cancel_event.set()
        self._end(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self.cancel(context)
            self.report({"WARNING"}, f"{self.bl_label} cancelled; nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self._progress is not None:
            context.window_manager.progress_update(int(100 * self._progress[0]))
            from ..addon.blender.background import progress_moved
            from ..addon.blender.props import redraw_panels

            if progress_moved(self._material):
                redraw_panels()  # the panel's progress bar
        if not self._future.done():
            return {"PASS_THROUGH"}
        self._end(context)
        try:
            result = self._future.result()
        except Exception as exc:  # noqa: BLE001 - reported; nothing was written
            self.report({"ERROR"}, f"{self.bl_label} failed, material unchanged: {exc}")
            return {"CANCELLED"}
        mat = bpy.data.materials.get(self._material)
        if mat is None:
            self.report({"ERROR"}, f"material '{self._material}' is gone; nothing written")
            return {"CANCELLED"}
        try:
            self.finish(context, mat, result)
        except Exception as exc:  # noqa: BLE001 - the writers restore what they touched
            self.report({"ERROR"}, f"{self.bl_label} failed, material unchanged: {exc}")
            return {"CANCELLED"}
        return {"FINISHED"}
