"""One BLAS thread per process for the control loops: the MPC's matrices are small (a second
BLAS thread costs more than it saves: Sim 2 runs 1.2x faster on one), and the Monte Carlo
workers and agent processes already use every core. Called at the process edges (the CLI,
the workers), not by the computation."""

from __future__ import annotations

from threadpoolctl import threadpool_limits

_limiter = None


def single_blas_thread() -> None:
    global _limiter
    if _limiter is None:
        _limiter = threadpool_limits(limits=1, user_api="blas")


__all__ = ["single_blas_thread"]
