"""Run sweep tasks serially here or on a Dask ``distributed`` cluster.

``executor(scheduler, workers)`` yields an object with ``call(fn, *args)`` and
``map([(fn, *args), ...], progress)`` (results in input order, tqdm bar with ETA).
With a scheduler address it connects a Client; with ``workers=N`` it starts a
LocalCluster of N single-threaded worker processes (each builds its own OpenCL
context; clrestir.sweep caches one Renderer per worker process).
"""

from __future__ import annotations

from contextlib import contextmanager

from .errors import ClrestirError


class SerialExecutor:
    local = True

    def call(self, fn, *args):
        return fn(*args)

    def map(self, calls, progress=True, desc="tasks"):
        from tqdm import tqdm

        out = []
        for fn, *args in tqdm(calls, desc=desc, unit="task", disable=not progress):
            out.append(fn(*args))
        return out


class DaskExecutor:
    local = False

    def __init__(self, client):
        self.client = client

    def call(self, fn, *args):
        fut = self.client.submit(fn, *args, pure=False)
        return _result(fut, f"task {getattr(fn, '__name__', fn)}")

    def map(self, calls, progress=True, desc="tasks"):
        """Results in input order. A task only has a result once its function returned
        on a worker: a worker that dies mid-task (killed, out of memory) contributes
        nothing, the scheduler reruns the task on a live worker (a LocalCluster's
        nanny restarts the dead one), and after ``distributed.scheduler.allowed-failures``
        deaths the task fails with one ClrestirError naming it. So no result, and no
        sweep row, ever comes from a partial task."""
        from distributed import as_completed
        from tqdm import tqdm

        futures = [self.client.submit(fn, *args, pure=False) for fn, *args in calls]
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(futures)
        done = [False] * len(futures)
        try:
            with tqdm(total=len(futures), desc=desc, unit="task", disable=not progress) as bar:
                for fut in as_completed(futures):
                    i = index[fut.key]
                    out[i] = _result(fut, f"task {i} of {len(futures)} ({getattr(calls[i][0], '__name__', '?')})")
                    done[i] = True
                    bar.update(1)
        except BaseException:
            self.client.cancel(futures)  # an interrupt or a failure: nothing keeps running
            raise
        if not all(done):  # as_completed yields each future once; this is a guard, not a path
            raise ClrestirError(f"{desc}: {done.count(False)} of {len(futures)} tasks returned no result")
        return out


def _result(fut, what: str):
    """A finished future's value; a task whose workers kept dying is one line."""
    from distributed import KilledWorker

    try:
        return fut.result()  # re-raises a task's own exception here
    except KilledWorker as err:
        raise ClrestirError(f"{what}: its worker died while running it, and again on every retry "
                            f"(killed, or out of memory): {' '.join(str(err).split())}") from None


@contextmanager
def executor(scheduler: str | None = None, workers: int | None = None):
    """Serial (both None), a Client on ``scheduler``, or a LocalCluster of ``workers``."""
    if scheduler is None and workers is None:
        yield SerialExecutor()
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ClrestirError("--scheduler/--workers need Dask: pip install 'dask[distributed]'") from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except OSError as err:
            raise ClrestirError(f"--scheduler {scheduler}: cannot connect ({err})") from None
        try:
            yield DaskExecutor(client)
        finally:
            client.close()
        return
    if not isinstance(workers, int) or workers < 1:
        raise ClrestirError(f"--workers: must be an integer >= 1, got {workers!r}")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    try:
        yield DaskExecutor(client)
    finally:
        client.close()
        cluster.close()
