"""One BLAS thread for the physics' linear algebra.

The transport, beam-diffusion and adding-doubling solvers multiply and invert many small matrices (a few dozen
rows, batched over frequencies). A multi-threaded BLAS splits each into threads that spin while they wait; on a
machine whose cores are busy (Blender rendering, a second bake) that collapses: a transport skin profile took
63 s with two CPU-bound processes beside it against 4.3 s with one BLAS thread (3.1 s and 2.8 s on an idle
machine: one thread is faster there too). threadpoolctl limits the threads of the BLAS libraries loaded in this
process for the duration of a call only, so the user's own numpy work elsewhere in Blender keeps its setting
(no environment variables). Without threadpoolctl the calls run unchanged.
"""

from __future__ import annotations

import functools

_CONTROLLER: list = []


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


def one_blas_thread(fn):
    """Decorator: run ``fn`` with the BLAS libraries limited to one thread."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        ctl = _controller()
        if ctl is None:
            return fn(*args, **kwargs)
        with ctl.limit(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper
