#!/usr/bin/env bash
# The paper's experiments (section 5): line, arc and spiral x pid, ccc and ff_ccc, each run
# through the node graph with scripts/run_experiment.sh and recorded as an MCAP bag.
#
#   scripts/run_paper_experiments.sh [--out DIR] [--quick] [--rate HZ] [--seed N] [--domain ID]
#                                    [--compose] [--strategies all|NAME,NAME...]
#                                    [--profile ideal|prototype|FILE]
#
# Writes DIR/bags/<path>_<strategy>/ (one bag per run), DIR/results.json,
# DIR/results.md (our figures beside the paper's), DIR/report.html (the same, interactive
# and self-contained: docs/visualising.md) and DIR/figures/ (contour error per
# path, X/Y velocity errors, branch driving forces: the paper's Figs. 11-19), and prints
# the results table. --quick runs the first quarter of each path at the same speeds.
# Default DIR: out. The experiment matrix lives in
# ompr_ws/src/ompr_experiments/config/paper_experiments.yaml. The runs use a ROS domain of
# their own (a free id, held with the tests' lock files /tmp/ompr_ros_domain_ID.lock, never
# env.sh's shared default 77), so another graph on the machine cannot cross-talk with them;
# --domain ID chooses one. --compose: every run with the plant and the controller in one
# process (run_experiment.sh --compose: the same bags and results, faster). The runs use
# the matrix's timing (a smooth start and stop, as run_experiment.sh's default for these
# paths); the --quick runs are shorter than the paper's, and `bag_tool compare` says so
# beside the table. Bad options: exit 2 (the first run's check names them). Ctrl-C or
# SIGTERM stops the run going on (its bag is kept, marked incomplete) and the matrix:
# exit 130 / 143, the bags of the finished runs kept.
# --strategies: the strategies of the matrix (default: the paper's three, as in
# paper_experiments.yaml); `all` is every registered strategy (docs/strategies.md) but the
# learning one, which needs more than one pass.
# --profile NAME: every run with that plant profile (run_experiment.sh --profile); for a
# profile other than ideal the table is then printed beside the ideal profile's (batch
# mode: the same trajectories as the graph) and the paper's, with the velocity errors under
# each definition (DIR/profile_results.md, .json; python -m ompr_experiments.profile_report).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT=out QUICK=0 RATE=1000 SEED=0 DOMAIN= COMPOSE=() STRATEGIES=() PROFILE=
while [[ $# -gt 0 ]]; do
  case "$1" in
    --out) OUT="${2:?}"; shift 2 ;;
    --quick) QUICK=1; shift ;;
    --rate) RATE="${2:?}"; shift 2 ;;
    --seed) SEED="${2:?}"; shift 2 ;;
    --domain) DOMAIN="${2:?}"; shift 2 ;;
    --compose) COMPOSE=(--compose); shift ;;
    --strategies) STRATEGIES=(--strategies "${2:?}"); shift 2 ;;
    --profile) PROFILE="${2:?}"; shift 2 ;;
    -h|--help) sed -n '2,27p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "run_paper_experiments: error: unknown option $1" >&2; exit 2 ;;
  esac
done

echo "run_paper_experiments: setting up (first run: a few minutes)"
"$REPO/scripts/setup.sh" | sed 's/^/  /'
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh"
if [[ -z $DOMAIN ]]; then
  # A free domain id, as tests/conftest.py takes one: the lock is held by this shell (and
  # the nodes, which inherit the descriptor) until the last of them exits.
  for ((i = 0; i < 101; i++)); do
    d=$(( ($$ + i) % 101 + 1 ))
    [[ $d == 77 ]] && continue
    exec {domain_fd}>"/tmp/ompr_ros_domain_$d.lock"
    if flock -n "$domain_fd"; then DOMAIN=$d; break; fi
    exec {domain_fd}>&-
  done
  if [[ -z $DOMAIN ]]; then
    echo "run_paper_experiments: error: no free ROS domain id in 1..101 (use --domain)" >&2
    exit 2
  fi
fi
export ROS_DOMAIN_ID="$DOMAIN"
echo "run_paper_experiments: ROS_DOMAIN_ID=$ROS_DOMAIN_ID"

mkdir -p "$OUT/bags" "$OUT/params"
if compgen -G "$OUT/bags/*" >/dev/null; then
  echo "run_paper_experiments: error: $OUT/bags is not empty (choose another --out)" >&2
  exit 2
fi
CONFIG="$(python -c 'from ompr_experiments.paper import default_config_file as f; print(f())')"
QUICK_FLAG=(); [[ $QUICK == 1 ]] && QUICK_FLAG=(--quick)
PROFILE_FLAG=(); [[ -n $PROFILE ]] && PROFILE_FLAG=(--profile "$PROFILE")
# One parameter file per path (the planner's overrides of the matrix), and the run list.
PLAN="$(python -m ompr_experiments.paper plan --config "$CONFIG" \
         --params-dir "$OUT/params" "${QUICK_FLAG[@]}" "${STRATEGIES[@]}")" || exit 2
mapfile -t RUNS <<<"$PLAN"

started=$SECONDS
n=0
CHILD="" INTERRUPTED=""
# A signal stops the run going on (run_experiment.sh stops its graph and keeps its bag);
# SIGTERM for both: a background job of a script starts with SIGINT ignored.
trap 'INTERRUPTED=130; [[ -z $CHILD ]] || kill -TERM "$CHILD" 2>/dev/null || true' INT
trap 'INTERRUPTED=143; [[ -z $CHILD ]] || kill -TERM "$CHILD" 2>/dev/null || true' TERM
for run in "${RUNS[@]}"; do
  read -r path strategy params <<<"$run"
  n=$((n + 1))
  printf '[%d/%d] %-6s %-6s ' "$n" "${#RUNS[@]}" "$path" "$strategy"
  t0=$SECONDS
  log="$OUT/bags/${path}_${strategy}.log"
  "$REPO/scripts/run_experiment.sh" --path "$path" --strategy "$strategy" \
    --out "$OUT/bags/${path}_${strategy}" --rate "$RATE" --seed "$SEED" \
    --params "$params" --quiet "${COMPOSE[@]}" "${PROFILE_FLAG[@]}" >"$log" 2>&1 &
  CHILD=$!
  rc=0
  while :; do                           # (a trapped signal interrupts wait: wait again)
    wait "$CHILD" && rc=0 || rc=$?
    kill -0 "$CHILD" 2>/dev/null || break
  done
  CHILD=""
  if [[ -n $INTERRUPTED || $rc == 130 || $rc == 143 ]]; then
    echo "interrupted"
    echo "run_paper_experiments: interrupted: the bags of the runs before are kept;" \
         "$OUT/bags/${path}_${strategy} holds the interrupted run (incomplete)" >&2
    exit "${INTERRUPTED:-$rc}"
  fi
  if [[ $rc != 0 ]]; then
    echo "FAILED"
    cat "$log" >&2
    exit $(( rc == 2 ? 2 : 1 ))
  fi
  echo "$(tail -n 1 "$log")  ($((SECONDS - t0)) s)"
done
trap - INT TERM

ros2 run ompr_experiments bag_tool compare "$OUT"/bags/*_*/ --config "$CONFIG" \
  --json "$OUT/results.json" --markdown "$OUT/results.md" --figures "$OUT/figures"
ros2 run ompr_experiments bag_tool html "$OUT"/bags/*_*/ --config "$CONFIG" \
  --out "$OUT/report.html" >/dev/null
echo
cat "$OUT/results.md"
echo
if [[ -n $PROFILE && $PROFILE != ideal ]]; then
  echo "run_paper_experiments: profile $PROFILE beside the ideal profile (batch) and the paper"
  python -m ompr_experiments.profile_report --profile "$PROFILE" --bags "$OUT/bags" \
    --config "$CONFIG" --rate "$RATE" --seed "$SEED" "${QUICK_FLAG[@]}" \
    --json "$OUT/profile_results.json" --markdown "$OUT/profile_results.md"
  echo
fi
echo "run_paper_experiments: ${#RUNS[@]} runs in $((SECONDS - started)) s wall;" \
     "bags in $OUT/bags, figures in $OUT/figures, report $OUT/report.html"
