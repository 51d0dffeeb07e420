"""The BLAS thread limit of the physics' solvers (:mod:`multilayer_skin.addon.physics.blas`) when calls overlap."""

import threading

import pytest


def _blas_threads(threadpoolctl) -> list[int]:
    return [lib.num_threads for lib in threadpoolctl.ThreadpoolController().select(user_api="blas").lib_controllers]


def test_overlapping_calls_share_the_limit_and_restore_the_callers_setting():
    """Two threads in limited calls at once (a bake's lookup samples): the one that leaves first must not lift the
    limit under the other, and the last to leave restores the caller's setting, not the limited value."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from multilayer_skin.addon.physics.blas import one_blas_thread

    ctl = threadpoolctl.ThreadpoolController()
    if not ctl.select(user_api="blas").lib_controllers:
        pytest.skip("no BLAS library loaded")
    before = _blas_threads(threadpoolctl)
    if min(before) < 2:  # (no outer ``ctl.limit(2)``: under threadpoolctl only the thread holding a limit may set one)
        pytest.skip("the BLAS already runs one thread here")
    first_in, second_in, first_out = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    @one_blas_thread
    def in_main():
        seen["main"] = _blas_threads(threadpoolctl)

    in_main()  # a call in the main thread first (the CLI's, or a test's): it must not keep the other threads out

    @one_blas_thread
    def first():
        first_in.set()
        second_in.wait(10)

    @one_blas_thread
    def second():
        second_in.set()
        first_out.wait(10)
        seen["second, after the first left"] = _blas_threads(threadpoolctl)

    a = threading.Thread(target=first)
    a.start()
    assert first_in.wait(10)
    b = threading.Thread(target=second)
    b.start()
    a.join(10)
    first_out.set()
    b.join(10)
    assert seen["main"] == seen["second, after the first left"] == [1] * len(before)
    assert _blas_threads(threadpoolctl) == before
