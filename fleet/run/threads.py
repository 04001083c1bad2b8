"""One BLAS thread per process for the control loops: the MPC's matrices are small (a second
BLAS thread costs more than it saves: 300 Sim 2 steps beside another job take 10.4 s on one
thread, 16.5 s on two), and the Monte Carlo workers and agent processes already use every
core. Called at the process edges (the CLI, the workers), not by the computation."""

from __future__ import annotations

from threadpoolctl import threadpool_limits

_limiter = None


def single_blas_thread() -> None:
    """Limit every BLAS this process has loaded, and those numpy and scipy will use, to one
    thread. threadpoolctl reaches only libraries already loaded, so numpy's and scipy's
    OpenBLAS copies are loaded first (called before them, the limit used to reach none, and
    two processes' spinning BLAS threads made the wind field's products ~40x slower)."""
    global _limiter
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    _limiter = threadpool_limits(limits=1, user_api="blas")


__all__ = ["single_blas_thread"]
