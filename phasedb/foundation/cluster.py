"""Where a distributed computation runs: a local dask cluster or an existing scheduler.

The spectral model's dask fit (:meth:`phasedb.spectral.pca.SpectralPCA.fit_dask`) and the
transport (:func:`phasedb.transport.run`) take a ``distributed.Client``; :func:`dask_client`
makes the one both use, from the CLI's ``--workers N`` (a LocalCluster of N single-threaded
worker processes on this machine) or ``--scheduler ADDRESS`` (a running cluster's scheduler,
e.g. ``tcp://host:8786``). Foundation: it imports only :mod:`phasedb.foundation.errors` (and dask).
"""

from __future__ import annotations

import contextlib

import numpy as np

from .errors import ParameterError

__all__ = ["dask_client", "CONNECT_TIMEOUT_S"]

#: How long to try reaching a --scheduler before giving up, seconds.
CONNECT_TIMEOUT_S = 10


def _connect(Client, address: str):
    """``Client(address)``, given up after :data:`CONNECT_TIMEOUT_S` whatever answers there.

    dask's own timeout does not cover its handshake: a service that is not a scheduler and
    sends a plausible frame length then nothing would hold the connection for ever. The
    connection is made on a daemon thread, abandoned (with its socket) on a timeout.
    """
    import threading

    box = {}

    def connect():
        try:
            box["client"] = Client(address, timeout=CONNECT_TIMEOUT_S)
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=connect, name="phasedb-dask-connect", daemon=True)
    thread.start()
    thread.join(CONNECT_TIMEOUT_S + 1.0)
    if thread.is_alive():
        raise TimeoutError(f"no dask handshake within {CONNECT_TIMEOUT_S} s")
    if "error" in box:
        raise box["error"]
    return box["client"]


@contextlib.contextmanager
def dask_client(workers=None, scheduler=None):
    """A ``distributed.Client`` for ``workers`` local processes or ``scheduler``; or None.

    Parameters
    ----------
    workers : int, optional
        Start a LocalCluster of this many single-threaded worker processes (closed on exit).
    scheduler : str, optional
        Connect to the scheduler at this address instead.

    Yields
    ------
    distributed.Client or None
        None when neither is given (compute in this process).

    Raises
    ------
    ParameterError
        Both are given, or ``workers`` is not a positive integer.
    """
    if workers is not None and scheduler is not None:
        raise ParameterError("pass --workers N or --scheduler ADDRESS, not both")
    if workers is None and scheduler is None:
        yield None
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = _connect(Client, str(scheduler))
        # A service that is not a dask scheduler answers with bytes dask reads as a frame
        # length (MemoryError for exabytes, OverflowError) or as a malformed message.
        except (OSError, TimeoutError, ValueError, TypeError, MemoryError, OverflowError) as exc:
            raise ParameterError(
                f"--scheduler {str(scheduler)!r}: cannot reach a dask scheduler there "
                f"({type(exc).__name__}); check the address (tcp://host:8786), start one "
                "(dask scheduler), or use --workers N for a local cluster"
            ) from None
        with client:
            yield client
        return
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ParameterError(f"--workers must be an integer >= 1, got {workers!r}")
    with LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        yield client
