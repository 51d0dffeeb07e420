"""One worker thread for the add-on's heavy work (bakes, matches, maps), off Blender's main thread.

Callers read everything from bpy on the main thread first (bpy data is not thread-safe), submit a pure
Python function here, poll the future from a timer or a modal operator, and write the result back on the
main thread. One worker: two heavy jobs never compete for the cores, and they run in order.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

_POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="multilayer_skin")
#: What the worker is doing for a material, for the panel: material name → {"what": …, "progress": [fraction]}.
BUSY: dict[str, dict] = {}


def mark_busy(material: str, what: str, progress: list | None = None, cancellable: bool = False) -> None:
    """Show ``what`` (and ``progress[0]``, 0–1, updated by the worker) in the material's panel until
    :func:`mark_done`; ``cancellable``: Esc stops it (a modal operator runs it)."""
    BUSY[material] = {"what": what, "progress": progress if progress is not None else [0.0],
                      "cancellable": cancellable}


def mark_done(material: str) -> None:
    BUSY.pop(material, None)


def progress_moved(material: str) -> bool:
    """True once each time the material's progress has changed since the last call (redraw only then: a redraw
    costs the main thread tens of ms with software OpenGL, and a live re-bake has no steps to show)."""
    busy = BUSY.get(material)
    if busy is None:
        return False
    now = float(busy["progress"][0])
    if busy.get("shown") == now:
        return False
    busy["shown"] = now
    return True


def run_in_background(fn, *args, **kwargs) -> Future:
    """``fn(*args, **kwargs)`` in the worker thread."""
    return _POOL.submit(fn, *args, **kwargs)


def submit(inputs, progress=None, cancel=None) -> Future:
    """:func:`.material_bake.compute_bake` of ``inputs`` in the worker thread."""
    from .material_bake import compute_bake

    return run_in_background(compute_bake, inputs, progress, cancel)
