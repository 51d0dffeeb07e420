"""One BLAS thread for the physics' linear algebra.

The transport, beam-diffusion and adding-doubling solvers multiply and invert many small matrices (a few dozen
rows, batched over frequencies). A multi-threaded BLAS splits each into threads that spin while they wait; on a
machine whose cores are busy (Blender rendering, a second bake) that collapses: a transport skin profile took
63 s with two CPU-bound processes beside it against 4.3 s with one BLAS thread (3.1 s and 2.8 s on an idle
machine: one thread is faster there too). threadpoolctl limits the threads of the BLAS libraries loaded in this
process for the duration of a call only, so the user's own numpy work elsewhere in Blender keeps its setting
(no environment variables). Without threadpoolctl the calls run unchanged.

The limit is process-wide, so calls that overlap in several threads (a bake's lookup samples, two bakes) share one:
the first to enter sets it, the last to leave restores the caller's setting. Each call setting and restoring its
own would let the first to leave lift the limit under the others, and the last restore the limited value for good.
threadpoolctl (≥ 3.6, for OpenBLAS's process-wide pool) lets only one thread at a time change the setting, the
first to set it, until it gives that up; so whichever thread sets or restores the shared limit gives control back
at once, and the next (maybe another thread) can.
"""

from __future__ import annotations

import functools
import threading

_CONTROLLER: list = []
_LOCK = threading.Lock()
_HELD = {"calls": 0, "limiter": None}  # calls inside the limit now, and threadpoolctl's limiter they share


def _controller():
    """threadpoolctl's controller of the loaded BLAS libraries (made once numpy has loaded its BLAS), or None."""
    if not _CONTROLLER:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _CONTROLLER.append(None)
        else:
            _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


def _give_back_control() -> None:
    """Let another thread change OpenBLAS's setting after this one has (threadpoolctl ≥ 3.6; only if this thread
    holds that control)."""
    try:
        from threadpoolctl import OpenBLASController
    except ImportError:
        return
    clear = getattr(OpenBLASController, "clear_controlling_thread", None)
    if clear is not None:
        clear()


def _enter() -> None:
    with _LOCK:
        if _HELD["calls"] == 0:
            ctl = _controller()
            _HELD["limiter"] = None if ctl is None else ctl.limit(limits=1, user_api="blas")
            _give_back_control()
        _HELD["calls"] += 1


def _leave() -> None:
    with _LOCK:
        _HELD["calls"] -= 1
        if _HELD["calls"] == 0 and _HELD["limiter"] is not None:
            _HELD["limiter"].restore_original_limits()
            _give_back_control()
            _HELD["limiter"] = None


def one_blas_thread(fn):
    """Decorator: run ``fn`` with the BLAS libraries limited to one thread (shared by overlapping calls)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        _enter()
        try:
            return fn(*args, **kwargs)
        finally:
            _leave()

    return wrapper
