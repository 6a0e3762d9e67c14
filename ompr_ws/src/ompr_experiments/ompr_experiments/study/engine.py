"""Running a study's cells on a Dask cluster and streaming their rows into DIR.

No scheduler given: an embedded distributed.LocalCluster on this machine, one worker
process per core (or --workers N), one thread each, every socket bound to 127.0.0.1 (the
scheduler's HTTP endpoint, the dashboard when bokeh is installed, on a free port).
`--scheduler tcp://HOST:8786`: any running Dask cluster (`dask scheduler` /
`dask worker`, dask-jobqueue, Kubernetes); its workers need the project
installed (docs/studies.md). Cells are submitted as tasks (`cell_run.run_cell`); rows are
written as they complete, in completion order; a cell whose worker is lost comes back
from the scheduler as an error and becomes a failed row. Ctrl-C cancels what is not done,
writes the table and returns (finished rows are already on disk).
"""

import contextlib
import logging
import os
import sys
import time

from .cells import check_cells, expand, project_version
from .store import ResultStore


class Progress:
    """done / failed / ETA of a study: a bar redrawn in place on a terminal, a line per
    cell (at most one every `interval` s, and the last) on a pipe or file."""

    def __init__(self, total, already, stream=None, interval=2.0, label='study'):
        self.total, self.already = total, already
        self.done = self.failed = 0
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self.interval = interval
        self.label = label
        self.started = time.monotonic()
        self._last = 0.0

    def update(self, ok):
        self.done += 1
        self.failed += 0 if ok else 1
        now = time.monotonic()
        last = self.done == self.total
        if self.tty or last or now - self._last >= self.interval:
            self._last = now
            self._write(last)

    def text(self):
        elapsed = time.monotonic() - self.started
        left = self.total - self.done
        eta = elapsed / self.done * left if self.done else float('nan')
        eta_text = '%d:%02d' % divmod(int(round(eta)), 60) if eta == eta else '?'
        return '%d/%d done, %d failed, %d from before, ETA %s, %.0f s' % (
            self.done, self.total, self.failed, self.already, eta_text, elapsed)

    def close(self):
        """End the bar's line on a terminal when the study stops before its last cell."""
        if self.tty and self.done and self.done < self.total:
            self.stream.write('\n')
            self.stream.flush()

    def _write(self, last):
        if self.tty:
            width = 30
            filled = int(width * self.done / self.total) if self.total else width
            self.stream.write('\r%s [%s%s] %s' % (self.label, '#' * filled,
                                                  '.' * (width - filled), self.text()))
            if last:
                self.stream.write('\n')
        else:
            self.stream.write('%s: %s\n' % (self.label, self.text()))
        self.stream.flush()


@contextlib.contextmanager
def dask_client(workers=None, scheduler=None):
    """A distributed.Client: on `scheduler` (an address), else on a LocalCluster of
    `workers` processes (default: the machine's cores) bound to 127.0.0.1."""
    from distributed import Client, LocalCluster
    if scheduler:
        client = Client(scheduler, timeout='30s')
        try:
            yield client
        finally:
            client.close()
        return
    import dask
    n = int(workers or os.cpu_count() or 1)
    # the workers' statistical profiler samples the running thread's stack every 10 ms:
    # a cost for the cells' pure-Python loop, and no use here
    with dask.config.set({'distributed.worker.profile.enabled': False}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host='127.0.0.1', dashboard_address='127.0.0.1:0',
                               worker_dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def task_of(spec, cell, out):
    """What a worker needs to run a cell (plain data: it travels to remote workers)."""
    return {'key': cell.key, 'index': cell.index, 'parameters': cell.parameters,
            'base': spec.base, 'mode': spec.mode, 'analysis': list(spec.analysis),
            'compose': spec.graph.get('compose', False),
            'bag_dir': os.path.join(out, 'bags', cell.key) if spec.keep_bags else None}


def lost_row(task, error):
    """The row of a cell whose task failed outside run_cell (a worker lost, ...)."""
    name = type(error).__name__
    if name == 'KilledWorker':
        text = 'worker lost while running the cell (KilledWorker: %s)' % error
    else:
        text = '%s: %s' % (name, error)
    return {'key': task['key'], 'cell': task['index'], 'status': 'failed',
            'error': text[:2000], 'worker': ''}


class StudyResult:
    def __init__(self, store, ran, skipped, failed, interrupted):
        self.store, self.ran, self.skipped = store, ran, skipped
        self.failed, self.interrupted = failed, interrupted

    @property
    def out(self):
        return self.store.out


def run_study(spec, out, *, workers=None, scheduler=None, client=None, retry_failed=False,
              progress_stream=None, check=True):
    """Run the cells of `spec` not yet in `out`; returns a StudyResult (ran, skipped,
    failed counts, interrupted by Ctrl-C or not). The spec's cells are checked first
    (SpecError before anything runs)."""
    cells = expand(spec)
    if check:
        check_cells(spec, cells)
    store = ResultStore(out, spec, cells, project_version())
    done = store.done(retry_failed)
    todo = [c for c in cells if c.key not in done]
    seen = set()
    todo = [c for c in todo if not (c.key in seen or seen.add(c.key))]   # equal cells: once
    progress = Progress(len(todo), len(cells) - len(todo), progress_stream)
    interrupted = False
    failed = 0
    try:
        if todo:
            with _client(client, workers, scheduler) as dask:
                failed, interrupted = _submit_all(dask, spec, todo, store, progress)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        progress.close()
        store.close()
    return StudyResult(store, progress.done, len(cells) - len(todo), failed, interrupted)


@contextlib.contextmanager
def _client(client, workers, scheduler):
    if client is not None:
        yield client
    else:
        with dask_client(workers, scheduler) as made:
            yield made


def _submit_all(dask, spec, todo, store, progress):
    """Submit every cell, record rows as they complete; (failed, interrupted)."""
    from distributed import as_completed
    from .cell_run import run_cell
    tasks = {}
    futures = []
    for cell in todo:
        task = task_of(spec, cell, store.out)
        future = dask.submit(run_cell, task, key='ompr-cell-%s-%s' % (cell.key, os.getpid()),
                             pure=False)
        tasks[future.key] = task
        futures.append(future)
    failed = 0
    try:
        for future in as_completed(futures):
            task = tasks[future.key]
            try:
                row = future.result()
            except Exception as error:          # the task itself failed (a worker lost)
                row = lost_row(task, error)
            store.add(row)
            ok = row.get('status') == 'ok'
            failed += 0 if ok else 1
            progress.update(ok)
    except KeyboardInterrupt:
        dask.cancel(futures, force=True)
        return failed, True
    return failed, False
