#!/usr/bin/env bash
# Run one contour control experiment through the node graph and record it as an MCAP bag.
#
#   scripts/run_experiment.sh --path PATH --strategy STRATEGY --out DIR [options]
#   scripts/run_experiment.sh --list [WHAT...]    paths, strategies, node parameters
#   scripts/run_experiment.sh --help
#
#   --path PATH        line | arc | spiral (eq. 57, the section 5 experiments), raster |
#                      concentric | archimedean (Fig. 4 tool paths), ellipse | lissajous |
#                      rose, or csv:FILE (rows x, y[, z] in m, at least 4)
#   --strategy S       pid | ccc | ff_ccc | ff_ccc_ilc
#   --out DIR          the bag directory to create: new or empty (or see --force)
#   --duration S       motion time of one pass, s: a whole multiple of the path's sample
#                      period (20 ms for line and arc, 40 ms for spiral); default: the preset's
#   --passes N         N passes of the same path in one run (1..10000; the report then
#                      gives the contour error of every pass)
#   --time-scaling smooth|constant
#                      Timing in force by default: line, arc and spiral start and stop
#                      smoothly, as the README's table (config/paper_experiments.yaml:
#                      ramp 1 s, at most half the duration); the other paths run at constant
#                      speed unless their preset or --params sets time_scaling. constant:
#                      eq. 57's constant speed (a velocity step at the start); smooth: the
#                      smooth start and stop for any path. The first line of the output says
#                      which timing the run uses.
#   --rate HZ          control rate, 10..20000 Hz, 1e9 / HZ a whole number (default 1000)
#   --mode M           lockstep (default: deterministic) or realtime (wall clock)
#   --seed N           seed of every random generator, 0..4294967295 (default 0)
#   --robot FILE       robot description YAML for every node (their robot_file)
#   --params FILE      ROS 2 parameter file, a section per node (trajectory_planner,
#                      serial_inverse_solver, servo_plant, contour_controller, recorder)
#   --profile NAME     plant profile under --params: ideal (default: the controller's own
#                      model), prototype (the imperfections of a real OMPR,
#                      docs/assumptions.md P20) or a parameter file
#   --force            reuse DIR when it holds a previous run's output: its bag
#                      (metadata.yaml, *.mcap, *.orig), logs/ and results.json are removed
#                      first; a DIR with anything else is refused
#   --compose          servo_plant and contour_controller in one process (`ros2 run
#                      ompr_experiments plant_and_controller`): the same nodes, topics and
#                      bag, a faster lock-step exchange; a failure of either stops both
#   --quiet            only errors and the final report line
#   --list [WHAT...]   `python -m ompr_experiments.cli.catalog WHAT...`: the paths,
#                      strategies and every node's parameters with units and ranges
#
# Every option, file and the whole reference trajectory are checked before any node
# starts; a problem exits 2 naming the option or file, key, value and rule, and writes
# nothing to DIR. Every node is then started with `ros2 run` (the real ros2cli where
# present, else the project's fallback), each in a process group of its own: recorder,
# trajectory_planner, serial_inverse_solver, marker_publisher (the viewer scene),
# servo_plant, contour_controller; their logs
# are written to DIR/logs/ as they run (with run.yaml, the run's parameter file). Progress
# is shown on a terminal, and as a line every 10 % (or 10 s) on a pipe or in CI. The run
# ends when the plant has simulated the reference plus its settle time; then every node
# is stopped with SIGINT, the recorder last, and DIR holds the bag (metadata.yaml,
# DIR_0.mcap) and logs/; the last line is the `bag_tool report --brief` line.
#
# Exit status: 0 the run is complete; 1 a node failed (named, with its exit status or the
# signal that killed it; the others are stopped, what was recorded is kept); 2 bad options
# or files; 130 on SIGINT, 143 on SIGTERM (the graph is stopped, the recorder closes the
# bag: it holds the run up to the signal and `bag_tool report` marks it incomplete).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
HELP_LINES=$(awk 'NR > 1 && !/^#/ { print NR - 1; exit }' "${BASH_SOURCE[0]}")
help() { sed -n "2,${HELP_LINES}p" "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
usage_error() {
  echo "run_experiment: error: $*" >&2
  sed -n '4,6p' "${BASH_SOURCE[0]}" | sed 's/^# *//' |
    awk '{ print (NR == 1 ? "usage: " : "       ") $0 }' >&2
  echo "(scripts/run_experiment.sh --help describes every option)" >&2
  exit 2
}

PATH_NAME="" STRATEGY="" OUT="" DURATION="" PASSES="" RATE=1000 MODE=lockstep SEED=0
PARAMS="" ROBOT="" TIME_SCALING="" QUIET=0 COMPOSE=0 FORCE=0 LIST=0 PROFILE=
need_value() {  # need_value <option> <remaining argument count> [<value>]
  [[ $2 -ge 2 && -n "${3:-}" && "${3:-}" != --* ]] || usage_error "$1 needs a value"
}
is_number() { [[ $1 =~ ^([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$ ]]; }
is_integer() { [[ $1 =~ ^[0-9]+$ ]]; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --path|--strategy|--out|--duration|--passes|--rate|--mode|--seed|--params|--robot|\
    --time-scaling|--profile)
      need_value "$1" $# "${2:-}"
      case "$1" in
        --path) PATH_NAME="$2" ;;
        --strategy) STRATEGY="$2" ;;
        --out) OUT="$2" ;;
        --duration) is_number "$2" || usage_error "--duration: '$2' is not a positive number of seconds"
                    DURATION="$2" ;;
        --passes) is_integer "$2" || usage_error "--passes: '$2' is not a whole number"
                  PASSES="$2" ;;
        --rate) is_number "$2" || usage_error "--rate: '$2' is not a positive number of Hz"
                RATE="$2" ;;
        --mode) MODE="$2" ;;
        --seed) is_integer "$2" || usage_error "--seed: '$2' is not a whole number >= 0"
                SEED="$2" ;;
        --params) PARAMS="$2" ;;
        --robot) ROBOT="$2" ;;
        --profile) PROFILE="$2" ;;
        --time-scaling) [[ $2 == smooth || $2 == constant ]] ||
                          usage_error "--time-scaling: must be smooth or constant, got '$2'"
                        TIME_SCALING="$2" ;;
      esac
      shift 2 ;;
    --quiet) QUIET=1; shift ;;
    --compose) COMPOSE=1; shift ;;
    --force) FORCE=1; shift ;;
    --list) LIST=1; shift; break ;;
    -h|--help) help; exit 0 ;;
    *) usage_error "unknown option $1" ;;
  esac
done
if [[ $LIST == 0 ]]; then
  [[ -n "$PATH_NAME" && -n "$STRATEGY" && -n "$OUT" ]] ||
    usage_error "--path, --strategy and --out are required"
fi

say() { [[ $QUIET == 1 ]] || echo "$@"; }

# Interrupted before any node runs: nothing to stop (bash runs these once the command in
# the foreground has ended).
trap 'exit 130' INT
trap 'exit 143' TERM
SETUP_LOG="$(mktemp)"
if ! "$REPO/scripts/setup.sh" >"$SETUP_LOG" 2>&1; then
  cat "$SETUP_LOG" >&2; rm -f "$SETUP_LOG"; exit 1
fi
rm -f "$SETUP_LOG"
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh"
if [[ $LIST == 1 ]]; then
  exec python -m ompr_experiments.cli.catalog "$@"
fi

PREPARE=(python -m ompr_experiments.cli.prepare_run --path "$PATH_NAME" --strategy "$STRATEGY"
         --out "$OUT" --rate "$RATE" --mode "$MODE" --seed "$SEED")
[[ -n "$DURATION" ]] && PREPARE+=(--duration "$DURATION")
[[ -n "$PASSES" ]] && PREPARE+=(--passes "$PASSES")
[[ -n "$PARAMS" ]] && PREPARE+=(--params "$PARAMS")
[[ -n "$ROBOT" ]] && PREPARE+=(--robot "$ROBOT")
[[ -n "$TIME_SCALING" ]] && PREPARE+=(--time-scaling "$TIME_SCALING")
[[ -n "$PROFILE" ]] && PREPARE+=(--profile "$PROFILE")
[[ $FORCE == 1 ]] && PREPARE+=(--force)
prepare_rc=0
ASSIGNMENTS="$("${PREPARE[@]}")" || prepare_rc=$?
[[ $prepare_rc == 0 ]] || exit $(( prepare_rc == 2 || prepare_rc == 130 ? prepare_rc : 1 ))
eval "$ASSIGNMENTS"          # ROBOT_FILE GAINS_FILE BAG_DIR LOG_DIR RUN_PARAMS USER_PARAMS TIMING
PARAM_FILES=(--params-file "$RUN_PARAMS")
[[ -n "$USER_PARAMS" ]] && PARAM_FILES+=(--params-file "$USER_PARAMS")

declare -A PACKAGE=([recorder]=ompr_experiments [trajectory_planner]=ompr_contour_ctrl
                    [serial_inverse_solver]=ompr_kinematics [servo_plant]=ompr_sim_plant
                    [contour_controller]=ompr_contour_ctrl
                    [plant_and_controller]=ompr_experiments [marker_publisher]=ompr_experiments)
if [[ $COMPOSE == 1 ]]; then
  PLANT=plant_and_controller; LOOP=(plant_and_controller)
else
  PLANT=servo_plant; LOOP=(servo_plant contour_controller)
fi
NODES=(recorder trajectory_planner serial_inverse_solver marker_publisher "${LOOP[@]}")
declare -A PID=() RC=() NODE_OF=()
# bash >= 5.1: `wait -n -p` returns as soon as one node (or the progress ticker) ends
WAIT_N=0; (( BASH_VERSINFO[0] > 5 || (BASH_VERSINFO[0] == 5 && BASH_VERSINFO[1] >= 1) )) && WAIT_N=1
GRACE=10          # s a running node gets to stop after SIGINT (the recorder closes the bag)
GRACE_STARTING=2  # s for the nodes while the plant has not started (nothing to drain)
STOPPING=0 ESCALATE=0 SIGNAL_RC="" TICKER="" STARTING=""

start_node() {
  local name="$1"
  STARTING=$name
  setsid ros2 run "${PACKAGE[$name]}" "$name" --ros-args "${PARAM_FILES[@]}" \
    >"$LOG_DIR/$name.log" 2>&1 &
  PID[$name]=$!
  NODE_OF[$!]=$name
  STARTING=""
}

adopt_starting() {  # adopt_starting <$!>: a signal whose trap ran between a node's fork
  # and `PID[...]=$!` in start_node would leave that node unknown, and running on after
  # the script: the trap's $! is its PID
  local pid="${1:-}"
  if [[ -n "$STARTING" && -z "${PID[$STARTING]:-}" && -n "$pid" && -z "${NODE_OF[$pid]:-}" ]]
  then
    PID[$STARTING]=$pid
    NODE_OF[$pid]=$STARTING
  fi
}

alive() { [[ -n "${PID[$1]:-}" ]] && kill -0 "${PID[$1]}" 2>/dev/null; }

reap() {  # collect the exit status of a node that has ended
  local name="$1" rc=0
  [[ -n "${RC[$name]:-}" || -z "${PID[$name]:-}" ]] && return 0
  { wait "${PID[$name]}"; } 2>/dev/null || rc=$?   # (no "Killed" line of bash's: see fail)
  RC[$name]=$rc
}

any_alive() { local name; for name in "$@"; do alive "$name" && return 0; done; return 1; }

plant_started() { grep -q 'started at rest' "$LOG_DIR/$PLANT.log" 2>/dev/null; }

status_text() {  # how a node's `ros2 run` ended: a signal (128 + N from a shell, 256 - N
  # from ros2run's negative return code) or an exit status
  local rc="$1" signal=0 name
  if (( rc > 128 && rc <= 192 )); then signal=$((rc - 128))
  elif (( rc > 192 && rc < 256 )); then signal=$((256 - rc)); fi
  if (( signal > 0 )) && name="$(kill -l "$signal" 2>/dev/null)"; then
    echo "was killed by SIG$name (exit status $rc)"
  else
    echo "exited with status $rc"
  fi
}

stop_nodes() {  # stop_nodes <grace s> <node>...: SIGINT to the process group of every one
  # of them at once, then SIGTERM to those still running after the grace time (at once
  # after a second signal to this script), then SIGKILL after as long again
  local grace="$1" name signal waited left; shift
  for signal in INT TERM KILL; do
    left=()
    for name in "$@"; do alive "$name" && left+=("$name"); done
    [[ ${#left[@]} -eq 0 ]] && break
    for name in "${left[@]}"; do
      # `ros2 run` starts the node in a process group of its own and forwards INT and TERM;
      # KILL ends only the wrapper, so it goes to the node itself first (a node stuck
      # where no signal handler runs would otherwise outlive the script)
      [[ $signal == KILL ]] && { pkill -KILL -P "${PID[$name]}" 2>/dev/null || true; }
      kill "-$signal" -- "-${PID[$name]}" 2>/dev/null || true
    done
    for ((waited = 0; waited < grace * 50; waited++)); do
      any_alive "${left[@]}" || break
      [[ $ESCALATE == 1 && $signal != KILL ]] && break
      sleep 0.02
    done
  done
  for name in "$@"; do reap "$name"; done
}

finish() {  # stop what still runs, the recorder last (it closes the bag)
  local grace=$GRACE
  plant_started || grace=$GRACE_STARTING
  [[ -n "$TICKER" ]] && { kill "$TICKER" 2>/dev/null || true; }
  stop_nodes "$grace" contour_controller serial_inverse_solver trajectory_planner \
    marker_publisher "$PLANT"
  stop_nodes "$GRACE" recorder
}

bag_written() { [[ -f "$BAG_DIR/metadata.yaml" ]] || compgen -G "$BAG_DIR/*.mcap" >/dev/null; }

exec {STDERR}>&2     # the script's stderr (a trap may run inside a `2>/dev/null` wait)
on_signal() {  # on_signal <INT|TERM> <exit status>
  adopt_starting "$!"
  exec 2>&"$STDERR"
  if [[ $STOPPING == 1 ]]; then          # a signal while stopping: no more grace
    ESCALATE=1; SIGNAL_RC=$2; return
  fi
  STOPPING=1
  [[ $QUIET == 1 ]] || echo
  echo "run_experiment: SIG$1: stopping the graph (again to stop it at once)" >&2
  finish
  if bag_written; then
    echo "run_experiment: interrupted: the bag in $BAG_DIR holds the run up to the signal" \
         "(incomplete), logs in $LOG_DIR" >&2
  else
    echo "run_experiment: interrupted before the recorder wrote a bag; logs in $LOG_DIR" >&2
  fi
  exit "$2"
}
trap 'on_signal INT 130' INT
trap 'on_signal TERM 143' TERM

fail() {  # fail <node> <text>
  [[ $QUIET == 1 ]] || echo
  STOPPING=1
  finish
  local kept="no bag was written"
  bag_written && kept="the bag at $BAG_DIR keeps what was recorded"
  echo "run_experiment: error: node $1 $2; the other nodes were stopped, $kept" \
       "(logs in $LOG_DIR/$1.log)" >&2
  tail -n 5 "$LOG_DIR/$1.log" 2>/dev/null | sed 's/^/  | /' >&2 || true
  exit 1
}

TTY=0; [[ -t 1 && $QUIET == 0 ]] && TTY=1
PROGRESS_PERIOD=10 LAST_LINE="" LAST_PRINT=$SECONDS
progress() {  # the plant's latest progress line: redrawn on a terminal; on a pipe a new
  # line for each new plant line (every 10 %), else every PROGRESS_PERIOD s
  [[ $QUIET == 1 ]] && return 0
  local line
  line="$(grep -o 'step [0-9]*/[0-9]* ([0-9]* %).*' "$LOG_DIR/$PLANT.log" 2>/dev/null \
          | tail -n 1 || true)"
  if [[ $TTY == 1 ]]; then
    [[ -n "$line" ]] && printf '\r  %s' "$line"
    return 0
  fi
  if [[ -n "$line" && "$line" != "$LAST_LINE" ]] || (( SECONDS - LAST_PRINT >= PROGRESS_PERIOD )); then
    if [[ -n "$line" ]]; then
      echo "  $line"
    elif plant_started; then
      echo "  running (${SECONDS} s)"
    else
      echo "  starting the nodes (${SECONDS} s)"
    fi
    LAST_LINE="$line" LAST_PRINT=$SECONDS
  fi
}

say "run_experiment: $PATH_NAME / $STRATEGY ($MODE, $RATE Hz, seed $SEED$([[ $COMPOSE == 1 ]] && echo ', composed')) -> $BAG_DIR"
say "  timing: $TIMING"
SECONDS=0

# The recorder first, so that it holds every message from the first one on.
start_node recorder
for _ in $(seq 1 600); do
  grep -q "recording .* topics to" "$LOG_DIR/recorder.log" 2>/dev/null && break
  alive recorder || { reap recorder; fail recorder "$(status_text "${RC[recorder]}") at start"; }
  sleep 0.05
done
grep -q "recording .* topics to" "$LOG_DIR/recorder.log" || fail recorder "did not start within 30 s"
for name in trajectory_planner serial_inverse_solver marker_publisher "${LOOP[@]}"; do
  start_node "$name"
done

TICK=1; [[ $TTY == 1 ]] && TICK=0.2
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
    fail "$name" "$(status_text "${RC[$name]}")"
  done
  if [[ $WAIT_N == 0 ]]; then
    progress
    sleep "$TICK"
  else
    # until the first node or the ticker ends (a node's status is kept for reap); a signal
    # interrupts the wait at once (trap)
    [[ -n "$TICKER" ]] && kill -0 "$TICKER" 2>/dev/null || { sleep "$TICK" & TICKER=$!; }
    running=("$TICKER")
    for name in "${NODES[@]}"; do alive "$name" && running+=("${PID[$name]}"); done
    ended="" ended_rc=0
    { wait -n -p ended "${running[@]}"; } 2>/dev/null || ended_rc=$?
    if [[ "$ended" == "$TICKER" ]]; then
      TICKER=""; progress
    elif [[ -n "$ended" && -n "${NODE_OF[$ended]:-}" ]]; then
      RC[${NODE_OF[$ended]}]=$ended_rc
    fi
  fi
done
[[ $TTY == 1 ]] && echo
STOPPING=1
finish
trap - INT TERM
[[ -z "$SIGNAL_RC" ]] || exit "$SIGNAL_RC"

bag_rc=0
ros2 run ompr_experiments bag_tool report "$BAG_DIR" --brief || bag_rc=$?
exit $bag_rc
