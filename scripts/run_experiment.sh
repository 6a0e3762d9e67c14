#!/usr/bin/env bash
# Run one contour control experiment through the node graph and record it as an MCAP bag.
#
#   scripts/run_experiment.sh --path <line|arc|spiral|raster|concentric|archimedean|csv:FILE>
#                             --strategy <pid|ccc|ff_ccc|ff_ccc_ilc> --out DIR
#                             [--duration S] [--passes N] [--rate HZ]
#                             [--mode lockstep|realtime] [--seed N] [--params FILE] [--quiet]
#                             [--compose] [--profile ideal|prototype|FILE]
#
# Every node is started with `ros2 run` (the real ros2cli where present, else the project's
# fallback), each in a process group of its own: recorder, trajectory_planner,
# serial_inverse_solver, servo_plant, contour_controller. The run ends when the plant has
# simulated the reference plus its settle time; then every node is stopped with SIGINT,
# the recorder last, and DIR holds the bag (metadata.yaml, DIR_0.mcap) and logs/.
# If a node fails, the others are stopped, what was recorded is kept, and the script
# exits 1 naming the node. Bad options or parameter files: exit 2 before any node starts.
# --passes N: N passes of the same path in one run (--duration is that of one pass); the
# report then also gives the contour error of every pass.
# --compose: servo_plant and contour_controller composed in one process
# (`ros2 run ompr_experiments plant_and_controller`, log plant_and_controller.log): the
# same nodes, topics and bag, a faster lock-step exchange (docs/performance.md); a
# failure of either node stops both, the plant braking first.
# --profile NAME: the plant profile (ompr_sim_plant/config/profiles: ideal, the default, or
# prototype, the imperfections of a real OMPR; or a parameter file), under --params.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,24p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 2; }

PATH_NAME="" STRATEGY="" OUT="" DURATION="" PASSES="" RATE=1000 MODE=lockstep SEED=0 PARAMS="" QUIET=0
COMPOSE=0 PROFILE=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --path) PATH_NAME="${2:?}"; shift 2 ;;
    --strategy) STRATEGY="${2:?}"; shift 2 ;;
    --out) OUT="${2:?}"; shift 2 ;;
    --duration) DURATION="${2:?}"; shift 2 ;;
    --passes) PASSES="${2:?}"; shift 2 ;;
    --rate) RATE="${2:?}"; shift 2 ;;
    --mode) MODE="${2:?}"; shift 2 ;;
    --seed) SEED="${2:?}"; shift 2 ;;
    --params) PARAMS="${2:?}"; shift 2 ;;
    --quiet) QUIET=1; shift ;;
    --compose) COMPOSE=1; shift ;;
    --profile) PROFILE="${2:?}"; shift 2 ;;
    -h|--help) usage ;;
    *) echo "run_experiment: error: unknown option $1" >&2; usage ;;
  esac
done
[[ -n "$PATH_NAME" && -n "$STRATEGY" && -n "$OUT" ]] || {
  echo "run_experiment: error: --path, --strategy and --out are required" >&2; usage; }

say() { [[ $QUIET == 1 ]] || echo "$@"; }

SETUP_LOG="$(mktemp)"
if ! "$REPO/scripts/setup.sh" >"$SETUP_LOG" 2>&1; then
  cat "$SETUP_LOG" >&2; rm -f "$SETUP_LOG"; exit 1
fi
rm -f "$SETUP_LOG"
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh"

WORK="$(mktemp -d "${TMPDIR:-/tmp}/ompr_run.XXXXXX")"
PREPARE=(python -m ompr_experiments.cli.prepare_run --path "$PATH_NAME" --strategy "$STRATEGY"
         --out "$OUT" --rate "$RATE" --mode "$MODE" --seed "$SEED" --write "$WORK/run.yaml")
[[ -n "$DURATION" ]] && PREPARE+=(--duration "$DURATION")
[[ -n "$PASSES" ]] && PREPARE+=(--passes "$PASSES")
[[ -n "$PARAMS" ]] && PREPARE+=(--params "$PARAMS")
[[ -n "$PROFILE" ]] && PREPARE+=(--profile "$PROFILE")
ASSIGNMENTS="$("${PREPARE[@]}")" || { rm -rf "$WORK"; exit 2; }
eval "$ASSIGNMENTS"                      # ROBOT_FILE, GAINS_FILE, BAG_DIR
PARAM_FILES=(--params-file "$WORK/run.yaml")
[[ -n "$PARAMS" ]] && PARAM_FILES+=(--params-file "$(cd "$(dirname "$PARAMS")" && pwd)/$(basename "$PARAMS")")

declare -A PACKAGE=([recorder]=ompr_experiments [trajectory_planner]=ompr_contour_ctrl
                    [serial_inverse_solver]=ompr_kinematics [servo_plant]=ompr_sim_plant
                    [contour_controller]=ompr_contour_ctrl
                    [plant_and_controller]=ompr_experiments)
if [[ $COMPOSE == 1 ]]; then
  PLANT=plant_and_controller; LOOP=(plant_and_controller)
else
  PLANT=servo_plant; LOOP=(servo_plant contour_controller)
fi
NODES=(recorder trajectory_planner serial_inverse_solver "${LOOP[@]}")
declare -A PID=() RC=() NODE_OF=()
# bash >= 5.1: `wait -n -p` returns as soon as one node ends (no polling while the graph runs)
WAIT_N=0; (( BASH_VERSINFO[0] > 5 || (BASH_VERSINFO[0] == 5 && BASH_VERSINFO[1] >= 1) )) && WAIT_N=1

start_node() {
  local name="$1"
  setsid ros2 run "${PACKAGE[$name]}" "$name" --ros-args "${PARAM_FILES[@]}" \
    >"$WORK/$name.log" 2>&1 &
  PID[$name]=$!
  NODE_OF[$!]=$name
}

alive() { [[ -n "${PID[$1]:-}" ]] && kill -0 "${PID[$1]}" 2>/dev/null; }

reap() {  # collect the exit status of a node that has ended
  local name="$1" rc=0
  [[ -n "${RC[$name]:-}" || -z "${PID[$name]:-}" ]] && return 0
  wait "${PID[$name]}" || rc=$?
  RC[$name]=$rc
}

any_alive() { local name; for name in "$@"; do alive "$name" && return 0; done; return 1; }

stop_nodes() {  # stop_nodes <node>...: SIGINT to the process group of every one of them at
  # once, then SIGTERM to those still running after 10 s, then SIGKILL
  local name signal waited left
  for signal in INT TERM KILL; do
    left=()
    for name in "$@"; do alive "$name" && left+=("$name"); done
    [[ ${#left[@]} -eq 0 ]] && break
    for name in "${left[@]}"; do kill "-$signal" -- "-${PID[$name]}" 2>/dev/null || true; done
    for waited in $(seq 1 500); do any_alive "${left[@]}" || break; sleep 0.02; done
  done
  for name in "$@"; do reap "$name"; done
}

finish() {  # stop what still runs (the recorder last), keep the logs next to the bag
  stop_nodes contour_controller serial_inverse_solver trajectory_planner "$PLANT"
  stop_nodes recorder
  mkdir -p "$BAG_DIR/logs"
  cp "$WORK"/*.log "$WORK/run.yaml" "$BAG_DIR/logs/" 2>/dev/null || true
  rm -rf "$WORK"
}

on_signal() {
  echo; echo "run_experiment: interrupted: stopping the graph, keeping the bag" >&2
  finish; exit 130
}
trap on_signal INT TERM

fail() {  # fail <node> <text>
  [[ $QUIET == 1 ]] || echo
  echo "run_experiment: error: node $1 $2; the other nodes were stopped, the bag at" \
       "$BAG_DIR keeps what was recorded (logs in $BAG_DIR/logs/$1.log)" >&2
  tail -n 5 "$WORK/$1.log" 2>/dev/null | sed 's/^/  | /' >&2 || true
  finish
  exit 1
}

say "run_experiment: $PATH_NAME / $STRATEGY ($MODE, $RATE Hz, seed $SEED$([[ $COMPOSE == 1 ]] && echo ', composed')) -> $BAG_DIR"

# The recorder first, so that it holds every message from the first one on.
start_node recorder
for _ in $(seq 1 600); do
  grep -q "recording .* topics to" "$WORK/recorder.log" 2>/dev/null && break
  alive recorder || { reap recorder; fail recorder "exited with status ${RC[recorder]} at start"; }
  sleep 0.05
done
grep -q "recording .* topics to" "$WORK/recorder.log" || fail recorder "did not start within 30 s"
for name in trajectory_planner serial_inverse_solver "${LOOP[@]}"; do
  start_node "$name"
done

TTY=0; [[ -t 1 && $QUIET == 0 ]] && TTY=1
while :; do
  for name in "${NODES[@]}"; do
    alive "$name" && continue
    reap "$name"
    if [[ "$name" == "$PLANT" && "${RC[$name]}" == 0 ]]; then
      break 2                            # the run is complete
    fi
    if [[ "$name" == contour_controller ]] && alive servo_plant; then
      # The plant notices the missing commands, brakes and stops by itself (recorded).
      for _ in $(seq 1 600); do alive servo_plant || break; sleep 0.05; done
    fi
    fail "$name" "exited with status ${RC[$name]}"
  done
  if [[ $TTY == 1 || $WAIT_N == 0 ]]; then
    if [[ $TTY == 1 ]]; then
      line="$(grep -o 'step [0-9]*/[0-9]* ([0-9]* %).*' "$WORK/$PLANT.log" 2>/dev/null \
              | tail -n 1 || true)"
      [[ -n "$line" ]] && printf '\r  %s' "$line"
    fi
    sleep 0.2
  else
    # until the first node ends (its status kept for reap); a signal interrupts it (trap)
    running=()
    for name in "${NODES[@]}"; do alive "$name" && running+=("${PID[$name]}"); done
    [[ ${#running[@]} -gt 0 ]] || continue
    ended="" ended_rc=0
    wait -n -p ended "${running[@]}" || ended_rc=$?
    [[ -n "$ended" && -n "${NODE_OF[$ended]:-}" ]] && RC[${NODE_OF[$ended]}]=$ended_rc
  fi
done
[[ $TTY == 1 ]] && echo
finish
trap - INT TERM

bag_rc=0
ros2 run ompr_experiments bag_tool report "$BAG_DIR" --brief || bag_rc=$?
exit $bag_rc
