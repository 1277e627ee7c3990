"""Where trials run: this process (one worker), a pool of local processes (``--workers N``), or an existing
Dask cluster (``--scheduler tcp://HOST:PORT``). Each backend yields trial records as they finish."""

import concurrent.futures
import multiprocessing
from collections.abc import Iterator

from models.errors import IdseError


def run_in_process(trials: list[dict]) -> Iterator[dict]:
    from idse.campaign.trial import run_trial

    for trial in trials:
        yield run_trial(trial)


def _worker_init() -> None:
    import logging

    logging.getLogger("drake").setLevel(logging.WARNING)


def run_on_processes(trials: list[dict], workers: int) -> Iterator[dict]:
    """Trials on ``workers`` local processes. Where the platform forks, each distinct closed loop is built here
    first and the forked workers inherit it (no build per worker); elsewhere workers are spawned and each builds
    a structure the first time it meets it."""
    from idse.campaign.trial import prebuild, run_trial

    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    if method == "fork":
        prebuild(trials)
    context = multiprocessing.get_context(method)
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                                initializer=_worker_init) as pool:
        futures = [pool.submit(run_trial, t) for t in trials]
        try:
            for future in concurrent.futures.as_completed(futures):
                yield future.result()
        finally:
            for f in futures:
                f.cancel()


def _check_reachable(address: str, timeout_s: float) -> None:
    """A plain TCP connect first: a refused or silent port fails at once rather than after Dask's retries."""
    import socket
    from urllib.parse import urlsplit

    if not address.startswith(("tcp://", "tls://")):
        return
    parts = urlsplit(address)
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or not port:
        raise IdseError(f"--scheduler: expected an address like tcp://HOST:PORT, got '{address}'")
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as e:
        raise IdseError(f"--scheduler: cannot reach the Dask scheduler at {address} "
                        f"({e.strerror or type(e).__name__})") from None


def connect_scheduler(address: str, timeout_s: float = 10.0):
    """A ``distributed.Client`` on ``address``; an unreachable scheduler is a one-line IdseError."""
    import logging

    if not address.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
        raise IdseError(f"--scheduler: expected an address like tcp://HOST:PORT, got '{address}'")
    _check_reachable(address, timeout_s)
    for name in ("distributed", "distributed.client", "distributed.comm"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    from distributed import Client

    try:
        return Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise IdseError(f"--scheduler: cannot reach the Dask scheduler at {address} "
                        f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'no answer'})") from None


def run_on_dask(trials: list[dict], client) -> Iterator[dict]:
    """The same trials on an existing Dask cluster (its workers import this package, e.g. the same venv)."""
    from distributed import as_completed

    from idse.campaign.trial import run_trial

    futures = [client.submit(run_trial, t, pure=False, key=f"idse-{t['id']}-{t['seed']}") for t in trials]
    try:
        for future in as_completed(futures, loop=client.loop):
            yield future.result()
    finally:
        for f in futures:
            f.cancel()


def run_trials(trials: list[dict], workers: int = 1, client=None) -> Iterator[dict]:
    """Trials on a Dask ``client`` when given, else on ``workers`` local processes (1: this process)."""
    if client is not None:
        return run_on_dask(trials, client)
    if workers <= 1:
        return run_in_process(trials)
    return run_on_processes(trials, workers)
