"""Where the independent fits of a sweep run: this process, a local process pool, or Dask.

Every sweep (:func:`.protocol.run_nested_cv`: the JAAD reproduction, the simulator demo,
the JAAD crossing benchmark) hands its fits to a :class:`FitExecutor`:

- :class:`InlineExecutor` runs each fit at once in this process (``jobs=1``);
- :class:`ProcessPoolFitExecutor` keeps ``jobs`` fits in flight in local worker processes
  (the default for ``jobs > 1``);
- :class:`DaskFitExecutor` sends them to a Dask ``distributed`` cluster: an existing
  scheduler (``tls://HOST:8786`` with certificates, or a plain ``tcp://HOST:8786``) or a
  :class:`distributed.LocalCluster` started for the run (``"local"``, ``jobs``
  single-threaded worker processes).

TLS: for a ``tls://`` address the client's certificates come from :func:`tls_security`:
the files given (the CLI's ``--tls-ca-file/--tls-cert/--tls-key``, named as
``dask scheduler`` / ``dask worker`` name theirs), else Dask's own configuration
(``distributed.comm.tls.ca-file``, ``distributed.comm.tls.client.cert`` / ``.key`` in
``~/.config/dask/*.yaml`` or ``DASK_DISTRIBUTED__COMM__TLS__...`` variables). Encryption is
then required: the client never falls back to plain TCP.

The sweep decides what runs and in which order; an executor only runs it. Each fit carries
its own seed, so the results do not depend on the executor nor on the order in which fits
finish: a run on a cluster gives the same numbers as a local run with the same seed.

Stan programs: :meth:`FitExecutor.prepare` runs a warm-up function once where the fits
will run before the first fit is sent; the model families use it to compile (or fetch
from the cache) their Stan programs. On a Dask cluster it runs on every worker: workers
of one machine share the toolchain's build cache and its lock, so a program is compiled
once per machine (once in all for a cache on a shared file system), never per fit.
Workers that join later compile on their first fit, under the same lock.

Threads: a fit's log density runs on ``n_threads`` threads (default every core, see
:func:`pystanfldcrf.estimator.default_threads`). The local pool and the LocalCluster give
their ``jobs`` workers ``PYSTANFLDCRF_THREADS = max(1, cores // jobs)``, so that jobs x
threads never exceeds the cores (unless PYSTANFLDCRF_THREADS is already set).

``make_executor(scheduler, jobs)`` picks one from the CLI's ``--scheduler`` / ``--jobs``;
:func:`run_tasks` is the loop every sweep runs on an executor (keep its slots busy, hand
back each result as it finishes, cancel what is left after an error).
"""

from __future__ import annotations

import logging
import os
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

logger = logging.getLogger(__name__)

DASK_HINT = ('Dask is not installed: pip install "distributed>=2024.1" '
             '(or pip install -e ".[dask]")')


def threads_per_job(jobs: int) -> int:
    """Threads each of ``jobs`` concurrent fits may use: the usable cores divided between
    them ($PYSTANFLDCRF_THREADS when set)."""
    from pystanfldcrf.estimator import THREADS_ENV, default_threads
    if os.environ.get(THREADS_ENV):
        return default_threads()
    return max(1, default_threads() // max(1, int(jobs)))


def _set_threads(n: int) -> None:
    """Worker initializer: the default thread count of the fits of this worker."""
    from pystanfldcrf.estimator import THREADS_ENV
    os.environ[THREADS_ENV] = str(n)


class FitExecutor:
    """Runs independent fits. Subclasses implement submit / wait_any; see the module doc.

    ``slots``: how many fits the caller should keep in flight (1 = one at a time, in
    submission order). Futures returned by :meth:`submit` are only passed back to
    :meth:`wait_any` and :meth:`result`. Use as a context manager or call :meth:`close`.
    """

    #: a short description for logs and reports ("inline", "process pool of 2", ...)
    name = "executor"

    @property
    def slots(self) -> int:
        return 1

    def prepare(self, fn: Callable[[], Any] | None) -> None:
        """Run ``fn()`` once in every place fits run (here: this process)."""
        if fn is not None:
            fn()

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        raise NotImplementedError

    def wait_any(self, futures: Sequence[Any]) -> list[Any]:
        """The futures among ``futures`` that are done (at least one; blocks until then)."""
        raise NotImplementedError

    def result(self, future: Any) -> Any:
        """The value of a done future; re-raises the fit's exception."""
        return future.result()

    def cancel(self, futures: Sequence[Any]) -> None:
        """Drop fits that are no longer wanted (a sweep that stopped on an error)."""
        for fut in futures:
            fut.cancel()

    def close(self) -> None:
        """Release workers (idempotent)."""

    def __enter__(self) -> FitExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class InlineExecutor(FitExecutor):
    """Each fit runs in this process at submission (one slot: strictly in order)."""

    name = "inline"

    def submit(self, fn, *args):
        fut: Future = Future()
        try:
            fut.set_result(fn(*args))
        except Exception as exc:  # handed to the caller through result()
            fut.set_exception(exc)
        return fut

    def wait_any(self, futures):
        return list(futures)


class ProcessPoolFitExecutor(FitExecutor):
    """``jobs`` local worker processes (concurrent.futures.ProcessPoolExecutor)."""

    def __init__(self, jobs: int) -> None:
        if jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {jobs}")
        self.jobs = int(jobs)
        self.name = f"process pool of {self.jobs}"
        self._pool: ProcessPoolExecutor | None = ProcessPoolExecutor(
            max_workers=self.jobs, initializer=_set_threads,
            initargs=(threads_per_job(self.jobs),))

    @property
    def slots(self) -> int:
        return self.jobs

    # prepare: the workers share this machine's build cache, so warming up here is enough

    def submit(self, fn, *args):
        if self._pool is None:
            raise RuntimeError("executor is closed")
        return self._pool.submit(fn, *args)

    def wait_any(self, futures):
        done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
        return list(done)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


def tls_security(ca_file: str | None = None, cert: str | None = None,
                 key: str | None = None) -> Any:
    """The :class:`distributed.Security` of a client that talks to a ``tls://`` scheduler.

    ``ca_file`` (the CA that signed the scheduler's and workers' certificates), ``cert``
    and ``key`` (this client's certificate and private key; ``key`` may be left out when
    ``cert`` holds both): paths, or ``None`` to take each from Dask's configuration
    (``distributed.comm.tls.ca-file``, ``distributed.comm.tls.client.cert``,
    ``distributed.comm.tls.client.key``). Raises ValueError naming what is missing.
    """
    import dask.config
    import distributed

    ca_file = ca_file or dask.config.get("distributed.comm.tls.ca-file", None)
    cert = cert or dask.config.get("distributed.comm.tls.client.cert", None)
    key = key or dask.config.get("distributed.comm.tls.client.key", None)
    for option, value in (("--tls-ca-file", ca_file), ("--tls-cert", cert), ("--tls-key", key)):
        if value and not value.lstrip().startswith("-----BEGIN"):
            from pathlib import Path
            if not Path(value).expanduser().is_file():
                raise ValueError(f"{option}: file not found: {value}")
    if not ca_file or not cert:
        raise ValueError("a tls:// scheduler needs the CA certificate and a client "
                         "certificate: --tls-ca-file and --tls-cert (and --tls-key), or "
                         "distributed.comm.tls.ca-file / .client.cert / .client.key in "
                         "Dask's configuration")
    return distributed.Security(tls_ca_file=ca_file, tls_client_cert=cert,
                                tls_client_key=key, require_encryption=True)


class DaskFitExecutor(FitExecutor):
    """Fits as tasks of a Dask ``distributed`` cluster.

    scheduler: ``"local"`` starts a LocalCluster of ``n_workers`` single-threaded worker
    processes for the lifetime of the executor (dashboard on a free port); any other
    string is a scheduler address (``tls://HOST:8786``, ``tcp://HOST:8786``) of a running
    cluster, whose workers must have pystanfldcrf (same version) installed. ``security``:
    the :class:`distributed.Security` to connect with (default for ``tls://``:
    :func:`tls_security` from Dask's configuration). ``client``: use an existing
    :class:`distributed.Client` instead (not closed by :meth:`close`).
    ``slots`` is the number of worker threads the scheduler knows of at each call (at
    least 1), so workers that join during a run get work.
    """

    def __init__(self, scheduler: str = "local", n_workers: int = 2, *,
                 client: Any = None, timeout: float = 30.0, security: Any = None) -> None:
        try:
            import distributed
        except ImportError as exc:  # pragma: no cover - distributed is a dev dependency
            raise ImportError(DASK_HINT) from exc
        self._distributed = distributed
        self._cluster = None
        self._own_client = client is None
        if client is not None:
            self.client = client
            self.name = f"dask client {client.scheduler.address}"
        elif scheduler == "local":
            if n_workers < 1:
                raise ValueError(f"n_workers must be at least 1, got {n_workers}")
            from pystanfldcrf.estimator import THREADS_ENV
            self._cluster = distributed.LocalCluster(
                n_workers=int(n_workers), threads_per_worker=1, processes=True,
                dashboard_address=":0",
                env={THREADS_ENV: str(threads_per_job(int(n_workers)))})
            self.client = distributed.Client(self._cluster)
            self.name = f"dask LocalCluster of {n_workers} workers"
        else:
            if security is None and scheduler.startswith("tls://"):
                security = tls_security()
            try:
                self.client = distributed.Client(scheduler, timeout=timeout,
                                                 security=security)
            except (OSError, TimeoutError, ValueError) as exc:
                raise OSError(f"cannot reach the Dask scheduler at {scheduler!r} within "
                              f"{timeout:g} s: {exc}") from exc
            self.name = f"dask scheduler {scheduler}"
        logger.info("%s (dashboard %s)", self.name, self.dashboard_link)

    @property
    def dashboard_link(self) -> str | None:
        try:
            return self.client.dashboard_link
        except Exception:  # no dashboard (bokeh missing or disabled)
            return None

    @property
    def slots(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def prepare(self, fn):
        if fn is None:
            return
        if not self.client.nthreads():
            logger.warning("%s has no workers yet; fits wait for one", self.name)
            return
        self.client.run(fn)   # every worker, concurrently; raises a worker's exception

    def submit(self, fn, *args):
        # pure=False: two fits with equal arguments are still two tasks
        return self.client.submit(fn, *args, pure=False)

    def wait_any(self, futures):
        done, _ = self._distributed.wait(list(futures), return_when="FIRST_COMPLETED")
        return list(done)

    def cancel(self, futures):
        if futures and self.client is not None:
            self.client.cancel(list(futures))

    def close(self) -> None:
        if self._own_client and getattr(self, "client", None) is not None:
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(scheduler: str | None = None, jobs: int = 1, *,
                  tls: dict[str, str | None] | None = None) -> FitExecutor:
    """The executor of the CLI options: no scheduler -> inline (jobs 1) or a process pool
    of ``jobs``; ``"local"`` -> Dask LocalCluster of ``jobs`` workers; an address -> that
    Dask scheduler (``jobs`` ignored: the cluster's workers decide). ``tls``: the
    ``ca_file`` / ``cert`` / ``key`` of :func:`tls_security` (a ``tls://`` address only)."""
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    given = {k: v for k, v in (tls or {}).items() if v}
    if given and not (scheduler or "").startswith("tls://"):
        raise ValueError("--tls-ca-file/--tls-cert/--tls-key need a tls://HOST:PORT "
                         f"scheduler, got {scheduler!r}")
    if scheduler is None or scheduler == "":
        return InlineExecutor() if jobs == 1 else ProcessPoolFitExecutor(jobs)
    security = tls_security(**given) if scheduler.startswith("tls://") else None
    return DaskFitExecutor(scheduler, n_workers=jobs, security=security)


def run_tasks(executor: FitExecutor, queue: deque,
              start: Callable[[Any], tuple[Callable[..., Any], tuple, Any]],
              finish: Callable[[Any, Callable[[], Any]], None], bar: Any = None) -> None:
    """Run every task of ``queue`` on ``executor``, ``executor.slots`` at a time.

    ``start(item)`` gives ``(fn, args, tag)`` for an item taken from the left of the
    queue; ``finish(tag, result)`` is called for each task as it finishes (in completion
    order) with a function that returns its value or raises its exception, and may add
    items to the queue (``appendleft`` to jump it). ``bar`` (a tqdm-like progress bar) is
    advanced after each ``finish`` and closed at the end. When ``start`` or ``finish``
    raises, the tasks still in flight are cancelled and the exception propagates."""
    pending: dict = {}
    try:
        while queue or pending:
            while queue and len(pending) < executor.slots:
                fn, args, tag = start(queue.popleft())
                pending[executor.submit(fn, *args)] = tag
            for fut in executor.wait_any(list(pending)):
                finish(pending.pop(fut), lambda f=fut: executor.result(f))
                if bar is not None:
                    bar.update(1)
    finally:
        executor.cancel(list(pending))   # left over only when the sweep stopped on an error
        if bar is not None:
            bar.close()


__all__ = ["DASK_HINT", "DaskFitExecutor", "FitExecutor", "InlineExecutor",
           "ProcessPoolFitExecutor", "make_executor", "run_tasks", "tls_security"]
