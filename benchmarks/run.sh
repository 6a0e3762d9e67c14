#!/usr/bin/env bash
# The performance figures of the node graph and the batch mode (issue 7): one JSON line
# per figure on stdout, each measured in this run next to its reference.
#
#   benchmarks/run.sh            # full: ~15-25 min on 2 cores (10 min simulated recorder run)
#   benchmarks/run.sh --quick    # short versions of everything (~5-8 min on 2 cores), a smoke run
#   benchmarks/run.sh --skip rss,soak,study     (names: lockstep, hotpath, strategies, guard, rss, soak, study)
#
# Figures: pingpong_hz, lockstep_steps_hz, lockstep_vs_pingpong (and both again as
# lockstep_composed_*: plant and controller in one process), batch_rtf, controller_step_us,
# plant_step_us, closed_loop_step_us, recorder_rss_mb, realtime_soak, study_cells_per_s,
# study_overhead, study_monte_carlo_s (the studies on Dask: benchmarks/bench_study.py)
# (benchmarks/bench_all.py says how each is measured; docs/performance.md has a run's
# numbers). Loopback DDS profile and a ROS domain of the benchmark's own, like the tests.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$REPO/scripts/setup.sh" >&2
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh"
exec python "$REPO/benchmarks/bench_all.py" "$@"
