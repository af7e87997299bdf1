"""Where a study's runs go: this process, local worker processes, or a dask.distributed
scheduler, all through ``run_one``; rows come back as runs finish."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time

from apfc import stops
from apfc.study.axes import SweepError
from apfc.study.runs import one_line, run_one

__all__ = ["SchedulerLost", "execute"]


class SchedulerLost(RuntimeError):
    """The dask scheduler went away during a study (killed, a network failure)."""


def _worker_init(parent: int) -> None:
    """In a local worker: exit as soon as the study's process is gone (killed, even by
    SIGKILL), rather than finish runs no one will record."""
    import threading

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class _sigint_ignored:
    """SIGINT ignored while the local workers start, so that they inherit it ignored (a
    signal mask is not inherited: the spawn resets it): a Ctrl-C at the terminal reaches
    the whole process group, and a worker still importing printed its own KeyboardInterrupt
    traceback. The study's process handles the signal and ends them; a Ctrl-C inside the
    few milliseconds of the start is lost (press it again)."""

    def __enter__(self):
        import signal
        import threading

        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, signal.SIG_IGN)

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _connect(Client, scheduler: str, seconds: float = 15.0):
    """A dask Client of ``scheduler``, or one line saying why not. Connecting runs in a
    thread given ``seconds``: dask can wait forever on a port that is not a scheduler's."""
    import threading

    box = {}

    def connect():
        try:
            box["client"] = Client(scheduler, timeout=seconds)
        except Exception as err:  # noqa: BLE001 - any failure to connect is one line
            box["error"] = err

    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(seconds + 5.0)
    if "client" in box:
        return box["client"]
    why = (one_line(box["error"]) if "error" in box
           else f"no answer in {seconds + 5:g} s; is it a dask scheduler's address?")
    raise SweepError(f"--scheduler: cannot reach {scheduler}: {why}")


def execute(docs, options, workers: int, scheduler: str | None):
    """Yield (index, row) as runs finish: in this process, in ``workers`` local processes,
    or on the dask.distributed scheduler at ``scheduler``."""
    if scheduler:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise SweepError("--scheduler needs dask.distributed: pip install 'apfc[studies]' "
                             "(or distributed)") from None
        client = _connect(Client, scheduler)
        if not client.scheduler_info().get("workers"):
            print(f"apfc sweep: the scheduler at {scheduler} has no workers yet; waiting for them "
                  "(Ctrl-C stops)", file=sys.stderr)
        futures = client.map(run_one, docs, [options] * len(docs), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        quiet = [logging.getLogger(n) for n in ("distributed", *logging.root.manager.loggerDict)
                 if n.startswith("distributed")]  # each may have a level of its own
        levels = [q.level for q in quiet]
        for q in quiet:  # a lost scheduler is one line below, not dask's reconnect tracebacks
            q.setLevel(logging.CRITICAL)
        try:
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as err:  # noqa: BLE001 - run_one returns rows; this is dask's own failure
                    why = one_line(err)
                    why = why.split("reason: ", 1)[1].rstrip(".") if "reason: " in why else why
                    raise SchedulerLost(f"--scheduler: lost the scheduler at {scheduler} ({why})") from None
                yield index[fut.key], row
        finally:
            with contextlib.suppress(Exception):
                client.cancel(futures)
                client.close(timeout=5)
            for q, level in zip(quiet, levels, strict=True):
                q.setLevel(level)
        return
    if workers <= 1:
        for i, doc in enumerate(docs):
            if stops.pending():  # a signal the set-up received: no run starts after it
                return
            yield i, run_one(doc, options)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed as done

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    finished = False
    try:
        with _sigint_ignored():  # each of the first submits starts a worker (spawn): they inherit SIGINT ignored
            futures = {pool.submit(run_one, doc, options): i for i, doc in enumerate(docs[:workers])}
        futures.update({pool.submit(run_one, doc, options): i for i, doc in enumerate(docs[workers:], workers)})
        for fut in done(futures):
            yield futures[fut], fut.result()
        finished = True
    finally:
        if not finished:  # interrupted: the runs under way are run again on resume, not waited for.
            # Killed before the shutdown closes their queues (a worker reading a closed queue
            # prints a traceback); SIGKILL, as a run catches SIGTERM, stops and takes the next
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.kill()
        pool.shutdown(wait=False, cancel_futures=True)
