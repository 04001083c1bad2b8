"""A Dask distributed cluster as a ``concurrent.futures.Executor`` (the ``cluster`` extra:
``pip install 'twfleet[cluster]'``), for the Monte Carlo's runs (``fleet montecarlo
--scheduler``). dask is imported only here, and only when a scheduler is asked for."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from concurrent.futures import Executor
from contextlib import contextmanager


class SchedulerError(RuntimeError):
    """The scheduler cannot be used: dask.distributed is missing, the address is malformed,
    or no scheduler (or no worker) answers within the timeout. The message is the reason."""


@contextmanager
def dask_executor(address: str, timeout_s: float = 10.0) -> Iterator[Executor]:
    """An Executor on the scheduler at ``address`` (``tcp://HOST:8786``), closed on exit.

    SchedulerError unless the scheduler answers within ``timeout_s`` and has at least one
    worker by then (else the runs would wait for ever). Every submission is a new task
    (``pure=False``): the cluster never hands back a cached result."""
    try:
        from dask.distributed import Client
        from distributed.comm import get_address_host_port
    except ImportError as exc:
        raise SchedulerError(
            "dask.distributed is not installed (pip install 'twfleet[cluster]')"
        ) from exc
    try:
        get_address_host_port(address)
    except ValueError as exc:
        raise SchedulerError(f"not a scheduler address ({exc})") from None
    reason = None
    try:
        client = Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, ValueError, TimeoutError) as exc:
        reason = str(exc)
    if reason is not None:
        # A half-made Client closes in its __del__, which needs its event loop: run it now,
        # while the loop is alive (left to the interpreter's exit, one Client rejected an
        # address after making its loop, then the exit waited 20 s and printed a traceback).
        gc.collect()
        raise SchedulerError(f"cannot reach the scheduler ({reason})")
    try:
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(
                f"the scheduler has no worker after {timeout_s:g} s "
                f"(start some: dask worker {address})"
            ) from exc
        ex = client.get_executor(pure=False)
        try:
            yield ex
        finally:
            ex.shutdown(wait=False)  # cancels what is still queued (after an error)
    finally:
        client.close()


__all__ = ["SchedulerError", "dask_executor"]
