#!/usr/bin/env python3
"""Benchmark of the studies (ompr_experiments.study on Dask): JSON lines on stdout.

  study_cells_per_s     cells finished per second of a Monte Carlo of the quick arc
                        (ff_ccc, 5 s + 0.5 s settle at 1 kHz, mass / friction mismatch
                        drawn per cell) on an embedded LocalCluster of 1 and of 2 worker
                        processes (the workers warmed up first: imports, compiled kernels);
                        value: the 2-worker rate, with the 1-worker rate and their ratio
                        (goal >= 1.7 on 2 cores)
  study_overhead        a cell's wall time (cell_run.run_cell in this process: the batch
                        mode's checks, the run, run_metrics, the row; the worker's
                        core.run_cache warm from the cells before, as on a worker) / the
                        bare run_batch of the same cell (goal <= 1.10), best of --repeat
                        each; also the cell against run_batch + run_metrics, against a
                        run_batch given the same warm cache (what is left: the checks,
                        run_metrics, the row), and the Dask round trip of a cell
                        (submit -> result on a warm LocalCluster) against run_cell
  study_monte_carlo_s   wall time of a --mc-cells Monte Carlo of the quick arc (default
                        1000) on the 2-worker LocalCluster, spec to results.csv

    benchmarks/bench_study.py [--cells 16] [--mc-cells 1000] [--repeat 3]
Heavy: run it under `flock /tmp/ompr_heavy.lock` (benchmarks/run.sh does).
"""

import argparse
import math
import os
import shutil
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_common  # noqa: E402

QUICK_ARC = {'path': 'arc', 'strategy': 'ff_ccc', 'seed': 1, 'duration': 5.0,
             'trajectory_planner.time_scaling': 'smooth', 'trajectory_planner.ramp_time': 1.0,
             'trajectory_planner.arc.sweep': math.pi / 2}


def write_spec(folder, name, count, seed=1):
    import yaml
    path = os.path.join(folder, name + '.yaml')
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump({'study': name, 'fixed': dict(QUICK_ARC), 'axes': [{'random': {
            'count': count, 'seed': seed, 'draws': {
                'servo_plant.mass_scale': {'uniform': [0.8, 1.2]},
                'servo_plant.friction_scale': {'uniform': [0.8, 1.2]}}}}]}, stream)
    return path


def timed_study(spec_file, out, workers):
    """(wall s of run_study on a warm LocalCluster of `workers`, StudyResult)."""
    from ompr_experiments.study.engine import dask_client, run_study
    from ompr_experiments.study.spec import load_spec
    spec = load_spec(spec_file)
    with dask_client(workers=workers) as client:
        warm = run_study(load_spec(write_spec(os.path.dirname(spec_file), 'warm%d' % workers,
                                              2 * workers, seed=99)),
                         out + '_warm', client=client, progress_stream=open(os.devnull, 'w'))
        assert warm.failed == 0
        started = time.monotonic()
        result = run_study(spec, out, client=client, progress_stream=open(os.devnull, 'w'))
        return time.monotonic() - started, result


def cells_per_s(work, cells):
    spec = write_spec(work, 'rate', cells)
    rates = {}
    for workers in (1, 2):
        wall, result = timed_study(spec, os.path.join(work, 'rate%d' % workers), workers)
        assert result.failed == 0 and result.ran == cells
        rates[workers] = cells / wall
    bench_common.emit('study_cells_per_s', round(rates[2], 3), 'cells/s',
                      one_worker=round(rates[1], 3), ratio=round(rates[2] / rates[1], 3),
                      goal_ratio=1.7, cells=cells, cell='quick arc ff_ccc, 5.5 s at 1 kHz',
                      cpus=os.cpu_count(), load_average=bench_common.load_average())


def overhead(work, repeat):
    """A cell through run_cell against the bare run_batch of the same parameters."""
    from distributed import Client, LocalCluster
    from ompr_experiments.core.batch import run_batch
    from ompr_experiments.core.metrics import run_metrics
    from ompr_experiments.study.cell_run import run_cell, worker_cache
    from ompr_experiments.study.cells import expand
    from ompr_experiments.study.engine import task_of
    from ompr_experiments.study.spec import load_spec
    spec = load_spec(write_spec(work, 'overhead', 1))
    cell = expand(spec)[0]
    task = task_of(spec, cell, work)
    planner = {k.split('.', 1)[1]: v for k, v in QUICK_ARC.items()
               if k.startswith('trajectory_planner.')}
    planner['duration'] = QUICK_ARC['duration']
    plant = {'mass_scale': cell.parameters['servo_plant.mass_scale'],
             'friction_scale': [cell.parameters['servo_plant.friction_scale']] * 5}

    def bare(cache=None):
        return run_batch('arc', 'ff_ccc', seed=1, path_parameters=planner, plant_options=plant,
                         cache=cache)
    run_cell(task), bare(), bare(worker_cache())             # warm
    best = {'cell': math.inf, 'batch': math.inf, 'batch_metrics': math.inf,
            'cached_batch': math.inf}
    for _ in range(repeat):
        t0 = time.perf_counter()
        row = run_cell(task)
        t1 = time.perf_counter()
        data = bare()
        t2 = time.perf_counter()
        figures = run_metrics(data)
        t3 = time.perf_counter()
        cached = bare(worker_cache())
        t4 = time.perf_counter()
        assert row['status'] == 'ok' and row['max_contour_error_mm'] == \
            figures['max_contour_error_mm'] == run_metrics(cached)['max_contour_error_mm']
        best['cell'] = min(best['cell'], t1 - t0)
        best['batch'] = min(best['batch'], t2 - t1)
        best['batch_metrics'] = min(best['batch_metrics'], t3 - t1)
        best['cached_batch'] = min(best['cached_batch'], t4 - t3)
    # the Dask round trip of one cell on a warm one-worker cluster
    with LocalCluster(n_workers=1, threads_per_worker=1, host='127.0.0.1',
                      dashboard_address='127.0.0.1:0') as cluster, Client(cluster) as client:
        client.submit(run_cell, task, pure=False).result()
        round_trip = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            client.submit(run_cell, task, pure=False).result()
            round_trip = min(round_trip, time.perf_counter() - t0)
    bench_common.emit('study_overhead', round(best['cell'] / best['batch'], 3), 'ratio',
                      goal=1.10, cell_s=round(best['cell'], 4), run_batch_s=round(best['batch'], 4),
                      run_batch_and_metrics_s=round(best['batch_metrics'], 4),
                      cell_vs_run_batch_and_metrics=round(best['cell'] / best['batch_metrics'], 3),
                      cached_run_batch_s=round(best['cached_batch'], 4),
                      cell_vs_cached_run_batch=round(best['cell'] / best['cached_batch'], 3),
                      dask_round_trip_s=round(round_trip, 4),
                      dask_vs_cell=round(round_trip / best['cell'], 3), repeat=repeat,
                      definition='run_cell wall time / bare run_batch wall time, same cell, '
                      'best of repeat, one process', load_average=bench_common.load_average())


def monte_carlo(work, cells):
    from ompr_experiments.study.engine import dask_client, run_study
    from ompr_experiments.study.spec import load_spec
    spec = load_spec(write_spec(work, 'monte_carlo', cells, seed=7))
    started = time.monotonic()
    with dask_client(workers=2) as client:
        result = run_study(spec, os.path.join(work, 'mc'), client=client,
                           progress_stream=open(os.devnull, 'w'))
    wall = time.monotonic() - started
    bench_common.emit('study_monte_carlo_s', round(wall, 1), 's', cells=cells,
                      failed=result.failed, cells_per_s=round(cells / wall, 3), workers=2,
                      includes='cluster start, worker warm-up, check of every cell, '
                      'results.csv', cell='quick arc ff_ccc, mass and friction scale '
                      'U(0.8, 1.2)', load_average=bench_common.load_average())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cells', type=int, default=16)
    parser.add_argument('--mc-cells', type=int, default=1000)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--skip', default='', help='comma separated: rate, overhead, mc')
    args = parser.parse_args(argv)
    skip = set(filter(None, args.skip.split(',')))
    work = tempfile.mkdtemp(prefix='ompr_bench_study_')
    try:
        if 'overhead' not in skip:
            overhead(work, args.repeat)
        if 'rate' not in skip:
            cells_per_s(work, args.cells)
        if 'mc' not in skip:
            monte_carlo(work, args.mc_cells)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
