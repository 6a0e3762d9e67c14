"""Node `servo_plant`: the simulated servo drives and robot behind the servo command and
joint state topics (docs/architecture.md, "Lock-step protocol").

    ros2 run ompr_sim_plant servo_plant --ros-args -p mode:=lockstep -p seed:=1

Subscribes /ompr/joint_reference (latched: the first pose, where the plant starts at rest,
and the run length) and /ompr/servo_command. Publishes /joint_states (measured positions
and velocities, efforts = branch driving forces (N) and head torques (N*m), stamp = sim
time k*T), /ompr/tool_pose and /ompr/tool_twist (the true tool point, world frame), /clock,
/ompr/fault and /diagnostics.

Lock-step: state k is published, the command with step_index k is applied over
[kT, (k+1)T), state k+1 is published; while waiting, state k is republished every
republish_period; no command within command_timeout: brake, Fault, exit 1. After the
last reference sample + settle_time: final state, summary, exit 0.
Real time: the same start as lock-step (state 0 is published, and republished, until the
controller has answered it: the readiness handshake), then a steady wall-clock timer at T
steps the plant with the latest command. Late and missing commands are deadline misses,
counted with the stale ones and the worst lateness (/diagnostics, log). The run stops with
a Fault (brake, exit 1) when the plant has to hold (the latest command is older than
stale_command_limit: 'realtime_hold') or when more than deadline_miss_limit of the run's
periods missed their deadline ('deadline_misses').
Inputs (docs/architecture.md, "Validation of the inputs"): both topics are taken from one
writer each, the graph's own (ompr_kinematics.ros.writer_guard: the writer of the first
accepted message, known by its publisher GID); another writer's messages are dropped and
counted and the writer is reported once (log, Fault foreign_writer, /diagnostics), and
with foreign_writers: fault the plant brakes and stops. Every field is checked
(ompr_kinematics.core.message_checks): commands with NaN/Inf, a wrong size, an unknown
mode, a stamp that is not step_index x T, a position reference beyond the stroke or a
future step index, and bytes that are no ServoCommand at all, are rejected and logged,
never applied; older step indices are ignored. A MODE_HOLD command of the controller (its
fault, on /ompr/fault) brakes the plant and stops the run (Fault hold_commanded, exit 1).
A changed joint reference once one is held is refused (reference_changed).
"""

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ompr_kinematics.ros.conversions import msg_to_joint_samples
from ompr_kinematics.core.message_checks import (Bounds, MessageProblem, check_joint_reference,
                                                 check_servo_command)
from ompr_kinematics.core.robot_model import AXIS_NAMES, RobotConfigError, load_robot
from ompr_kinematics.core.samples import control_period_ns
from ompr_kinematics.ros.parameter_table import declare_table
from ompr_kinematics.ros.node_runner import check_parameters, run_node
from ompr_kinematics.ros.qos import CLOCK_QOS, DIAGNOSTICS_QOS, FAULT_QOS, LATCHED, STREAM
from ompr_kinematics.ros.writer_guard import GuardedInput, GuardedNode
from ompr_msgs.msg import Fault, JointReference, ServoCommand

from ..conversions import (ServoCommandReader, StateImages, read_servo_command_bytes,
                           stamp_of_step)
from ..core.plant import MODE_HOLD, CommandError, PlantState, ServoPlant
# The parameter table lives beside the node (no rclpy); its names are re-exported
# here, where prepare_run, the catalog and the tests import them.
from ..plant_parameters import NODE_NAME, PARAMETER_NAMES, PARAMETERS, plant_options

__all__ = ['NODE_NAME', 'PARAMETERS', 'PARAMETER_NAMES', 'ServoPlantNode', 'main']

JOINT_REFERENCE_TOPIC = '/ompr/joint_reference'
COMMAND_TOPIC = '/ompr/servo_command'
JOINT_STATE_TOPIC = '/joint_states'
TOOL_POSE_TOPIC = '/ompr/tool_pose'
TOOL_TWIST_TOPIC = '/ompr/tool_twist'
CLOCK_TOPIC = '/clock'
FAULT_TOPIC = '/ompr/fault'
DIAGNOSTICS_TOPIC = '/diagnostics'

_WAITING, _RUNNING, _DONE = 'waiting', 'running', 'done'


class ServoPlantNode(GuardedNode, Node):
    """Thin adapter between ServoPlant (core) and the topics of the node graph."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        values = declare_table(self, PARAMETERS)
        self.mode = values['mode']
        self.lockstep = self.mode == 'lockstep'
        rate = values['control_rate']
        try:
            self.period_ns = control_period_ns(rate)
        except ValueError as error:
            raise ValueError("parameter 'control_rate': %s" % error) from None
        self.T = self.period_ns * 1e-9
        self.command_timeout = values['command_timeout']
        self.startup_timeout = values['startup_timeout']
        self.republish_period = values['republish_period']
        self.expected_subscribers = values['expected_subscribers']
        self.settle_time = values['settle_time']
        self.stale_command_limit = values['stale_command_limit']
        self.deadline_miss_limit = values['deadline_miss_limit']
        self.brake_time = values['brake_time']
        options = plant_options(values, self.T)
        robot_file = values['robot_file'] or None
        self.robot = load_robot(robot_file)
        self.plant = ServoPlant(self.robot, options)

        # preallocated serialized messages (the hot path writes into them and publishes
        # the bytes; commands are taken raw: no Python message objects per step)
        self.images = StateImages(serialize_message, AXIS_NAMES)
        self.state = PlantState()
        self.command_reader = ServoCommandReader()

        self._create_endpoints(values['foreign_writers'])
        self._reset_run_state()

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        tick = min(0.01, self.republish_period / 2.0, max(self.command_timeout / 10.0, 1e-3))
        self.create_timer(tick, self.on_tick, clock=steady)
        self.create_timer(values['diagnostics_period'], self.publish_diagnostics, clock=steady)
        self.step_timer = None
        if self.mode == 'realtime':
            self.step_timer = self.create_timer(self.T, self.on_realtime_step, clock=steady,
                                                autostart=False)
        check_parameters(self)
        self.get_logger().info(
            '%s mode, %g Hz, %d inner steps (h = %.1f us), seed %d, robot %s; waiting for '
            'the joint reference and %d subscriber(s) of %s'
            % (self.mode, rate, self.plant.inner_steps, self.plant.h * 1e6, options.seed,
               self.robot.source, self.expected_subscribers, JOINT_STATE_TOPIC))

    def _create_endpoints(self, foreign_writers):
        """The publishers, and the guarded inputs (one writer each)."""
        self.joint_pub = self.create_publisher(JointState, JOINT_STATE_TOPIC, STREAM)
        self.pose_pub = self.create_publisher(PoseStamped, TOOL_POSE_TOPIC, STREAM)
        self.twist_pub = self.create_publisher(TwistStamped, TOOL_TWIST_TOPIC, STREAM)
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS)
        self.fault_pub = self.create_publisher(Fault, FAULT_TOPIC, FAULT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              DIAGNOSTICS_QOS)
        self.bounds = Bounds.from_model(self.robot)
        self.reference_data = None      # CDR bytes of the joint reference held
        self.inputs = GuardedInput(self, foreign_writers, self.on_foreign_writer)
        self.inputs.subscribe(JointReference, JOINT_REFERENCE_TOPIC, LATCHED,
                              self.on_raw_reference)
        self.inputs.subscribe(ServoCommand, COMMAND_TOPIC, STREAM, self.on_raw_command)
        # /clock goes out only while someone subscribes (use_sim_time nodes, the recorder):
        # checked on the tick timer, not per step
        self.clock_wanted = True

    def _reset_run_state(self):
        """The run's state before the joint reference: waiting, step 0, no counts."""
        self.phase = _WAITING
        self.done = False
        self.exit_code = None
        self.k = 0
        self.final_step = None
        self.q0 = None
        self.reference_duration = None
        self.created = time.monotonic()
        self.started = None
        self.state_time = None          # wall time state k was first published
        self.last_publish = None
        self.next_progress = 1
        self.stats = dict(commands=0, applied=0, rejected=0, ignored_old=0, future=0,
                          republished=0, late=0, missing=0, stale=0, held=0, overruns=0,
                          worst_late_steps=0)
        self.clock_started = None       # real time: wall time of the first timer period
        self.worst_lag = 0.0            # real time: s the steps fell behind the wall clock
        self.allowed_misses = None      # real time: deadline misses the run may have
        self.reject_codes = {}
        self.latencies = []
        self.publish_times = {}
        self.latest = None              # real time: the latest valid command
        self.latest_time = None
        self.fault_codes = set()
        self.max_effort = np.zeros(len(AXIS_NAMES))

    # ---------------------------------------------------------------------- reference
    def on_foreign_writer(self, topic, writer):
        text = self.inputs.foreign_text(topic, writer)
        self.get_logger().warning(text)
        if self.inputs.policy == 'fault' and self.phase == _RUNNING:
            self.fail('foreign_writer', text)
            return
        self.raise_fault('foreign_writer', text, Fault.SEVERITY_WARN)

    def on_raw_reference(self, data, writer):
        if self.reference_data is not None:
            if data != self.reference_data:
                text = ('a changed joint reference (%d bytes, %s) %s: refused, the held one '
                        'kept' % (len(data), writer, 'during the run' if self.phase !=
                                  _WAITING else 'before the start'))
                self.inputs.refuse(JOINT_REFERENCE_TOPIC, 'changed', text)
                self.raise_fault('reference_changed', text, Fault.SEVERITY_WARN)
            return
        try:
            msg = deserialize_message(data, JointReference)
        except Exception as error:           # rclpy raises RMWError / RuntimeError
            self._refuse_reference(writer, 'undecodable', '%d bytes that are no '
                                   'ompr_msgs/JointReference (%s)' % (len(data), error))
            return
        try:
            check_joint_reference(msg, self.bounds)
            joints = msg_to_joint_samples(msg)
            q0 = np.asarray(joints.position[0], dtype=float)
        except ValueError as error:          # MessageProblem is one
            self._refuse_reference(writer, 'invalid', 'joint reference rejected: %s' % error)
            return
        if not self.inputs.accept(JOINT_REFERENCE_TOPIC, writer):
            return
        self.reference_data = data
        self.q0 = q0
        self.reference_duration = float(joints.time[-1] - joints.time[0])
        self.final_step = int(math.ceil((self.reference_duration + self.settle_time)
                                        / self.T - 1e-9))
        self.get_logger().info(
            'joint reference: %d samples, %.3f s; the run is %d steps (%.3f s sim), start '
            'pose %s' % (joints.sample_count, self.reference_duration, self.final_step,
                         self.final_step * self.T, np.array2string(q0, precision=5)))

    def _refuse_reference(self, writer, reason, text):
        self.inputs.refuse(JOINT_REFERENCE_TOPIC, reason, text)
        if self.inputs.may_pin(JOINT_REFERENCE_TOPIC, writer):    # the graph's own: a fault
            self.raise_fault('bad_reference', text, Fault.SEVERITY_WARN)

    # ---------------------------------------------------------------------- start, tick
    def on_tick(self):
        if self.done:
            return
        now = time.monotonic()
        self.clock_wanted = self.clock_pub.get_subscription_count() > 0
        if self.phase == _WAITING:
            subscribers = self.joint_pub.get_subscription_count()
            if self.q0 is not None and subscribers >= self.expected_subscribers:
                self.start(now)
            elif self.startup_timeout > 0 and now - self.created > self.startup_timeout:
                what = 'no joint reference' if self.q0 is None else \
                    'only %d of %d subscriber(s) of %s' % (subscribers,
                                                           self.expected_subscribers,
                                                           JOINT_STATE_TOPIC)
                self.fail('startup_timeout', '%s within startup_timeout = %g s'
                          % (what, self.startup_timeout), brake=False)
            return
        if self.phase == _RUNNING and (self.lockstep or self.clock_started is None):
            # The first command may take the controller's start-up (its own reference,
            # compiled kernels, discovery of the recorder): startup_timeout covers it. In
            # real time this is the readiness handshake: state 0 until it is answered.
            limit, name = (self.startup_timeout, 'startup_timeout') if self.k == 0 and \
                self.startup_timeout > 0 else (self.command_timeout, 'command_timeout')
            if now - self.state_time > limit:
                self.fail('command_timeout',
                          'no valid command for step %d within %s = %g s: braking and '
                          'stopping' % (self.k, name, limit))
            elif now - self.last_publish >= self.republish_period:
                self.publish_state(republish=True)
                self.stats['republished'] += 1

    def start(self, now):
        self.plant.reset(self.q0)
        self.state.fill_from(self.plant.state)
        self.k = 0
        self.phase = _RUNNING
        self.started = now
        self.allowed_misses = int(math.floor(self.deadline_miss_limit * self.final_step
                                             + 1e-9))
        self.publish_state()
        self.get_logger().info('started at rest at the first reference pose: state 0 '
                               'published%s' % ('' if self.lockstep else
                                                '; the wall clock starts when it is answered'))
        if self.final_step == 0:
            self.finish()

    def start_clock(self):
        """Real time: the controller answered state 0 (it holds the joint reference, and
        with wait_for_recorder the recorder records): start the wall-clock periods."""
        now = time.monotonic()
        self.clock_started = now
        self.step_timer.reset()
        self.get_logger().info(
            'real time started: state 0 answered %.3f s after it was first published; '
            'deadline misses allowed: %d of %d periods (deadline_miss_limit %g)'
            % (now - self.started, self.allowed_misses, self.final_step,
               self.deadline_miss_limit))

    # ---------------------------------------------------------------------- commands
    def _reject(self, code, text, k):
        self.stats['rejected'] += 1
        count = self.reject_codes.get(code, 0) + 1
        self.reject_codes[code] = count
        if count <= 5 or count % 1000 == 0:
            self.get_logger().warn('command rejected (%s, #%d): %s' % (code, count, text))
        if count == 1:
            self.raise_fault(code, 'command rejected: %s' % text, Fault.SEVERITY_WARN, k)

    def on_raw_command(self, data, writer):
        if self.phase != _RUNNING:
            return
        try:
            msg = read_servo_command_bytes(data)
        except Exception as error:           # not a ServoCommand at all (rclpy's RMWError)
            self.stats['commands'] += 1
            self._reject('bad_command', 'malformed command (%d bytes: %s)' % (len(data), error),
                         self.k)
            return
        self.on_command(msg, writer)

    def on_command(self, msg, writer=None):
        """A ServoCommand, or a view of one (its arrays numpy, ompr_kinematics.ros.wire), of
        `writer` (ompr_kinematics.ros.writer_guard.Writer; None: taken as the graph's own)."""
        if self.phase != _RUNNING:
            return
        stats = self.stats
        stats['commands'] += 1
        idx = msg.step_index
        k = self.k
        if idx > k:
            self.stats['future'] += 1
            try:                       # a malformed one is named as such (it is never used)
                check_servo_command(msg, self.bounds, self.period_ns, stamp=False)
            except MessageProblem as error:
                self._reject('bad_command', 'step %d: %s' % (idx, error), k)
                return
            self._reject('future_step_index', 'step_index %d is ahead of the plant (step %d)'
                         % (idx, k), k)
            return
        lockstep = self.lockstep
        if lockstep:
            if idx < k:
                stats['ignored_old'] += 1           # an answer to a republished, older state
                return
        elif self.latest is not None and idx < self.latest.step_index:
            stats['ignored_old'] += 1
            return
        try:
            check_servo_command(msg, self.bounds, self.period_ns)
        except MessageProblem as error:
            self._reject('bad_command', 'step %d: %s' % (idx, error), k)
            return
        if writer is not None and not self.inputs.accept(COMMAND_TOPIC, writer):
            return
        command = self.command_reader.read(msg)
        if command.mode == MODE_HOLD:
            self.fail('hold_commanded', 'the controller commands a hold at step %d (its fault '
                      'is on /ompr/fault): braking and stopping' % idx)
            return
        if lockstep:
            try:        # ServoPlant.step checks the command; a bad one changes nothing
                self.advance(command)
            except CommandError as error:
                self._reject('bad_command', 'step %d: %s' % (idx, error), k)
            return
        try:
            self.plant.check_command(command)
        except CommandError as error:
            self._reject('bad_command', 'step %d: %s' % (idx, error), k)
            return
        self.command_reader.keep()
        sent = self.publish_times.get(idx)
        if sent is not None and self.clock_started is not None:   # not the handshake's
            self.latencies.append(time.monotonic() - sent)
            if len(self.latencies) > 100000:
                del self.latencies[:50000]
        self.latest = command
        self.latest_time = time.monotonic()
        if self.clock_started is None and idx == 0:
            self.start_clock()

    def advance(self, command):
        """Apply `command` (or hold with None) for step k and publish state k + 1; a bad
        command raises CommandError from ServoPlant.step before anything changed."""
        self.plant.step(command, out=self.state)
        self.k = self.state.step_index
        if command is not None:
            self.stats['applied'] += 1
        np.maximum(self.max_effort, np.abs(self.state.effort), out=self.max_effort)
        self.publish_state()
        if self.k * 10 >= self.next_progress * self.final_step:
            self._progress()
        if self.k >= self.final_step:
            self.finish()

    def on_realtime_step(self):
        """One wall-clock period: apply the latest valid command to step k. A command older
        than the step is late and an absent one missing (deadline misses); one older than
        stale_command_limit makes the plant hold, which stops the run (a real drive would
        have braked: the figures of such a run are not the controller's)."""
        if self.phase != _RUNNING:
            return
        k = self.k
        command = self.latest
        stats = self.stats
        lag = time.monotonic() - (self.clock_started + (k + 1) * self.T)
        if lag > self.worst_lag:
            self.worst_lag = lag
        if command is None or command.step_index < k:
            if command is None:
                stats['missing'] += 1
            else:
                stats['late'] += 1
                stats['worst_late_steps'] = max(stats['worst_late_steps'],
                                                k - command.step_index)
            if command is None or (k - command.step_index) * self.T > \
                    self.stale_command_limit:
                if command is not None:
                    stats['stale'] += 1
                stats['held'] += 1
                self.fail('realtime_hold', 'the plant had to hold at step %d: %s (real '
                          'time needs a command every %g s; stale_command_limit %g s)' % (
                              k, 'no command yet' if command is None else
                              'the latest command is that of step %d, %d steps old' % (
                                  command.step_index, k - command.step_index),
                              self.T, self.stale_command_limit))
                return
            misses = stats['late'] + stats['missing']
            if misses > self.allowed_misses:
                self.fail('deadline_misses', '%d control periods missed their deadline by '
                          'step %d (late or missing commands), more than deadline_miss_limit '
                          '%g of the run\'s %d periods allows (%d); worst lateness %d steps'
                          % (misses, k, self.deadline_miss_limit, self.final_step,
                             self.allowed_misses, stats['worst_late_steps']))
                return
        start = time.monotonic()
        self.advance(command)
        if time.monotonic() - start > self.T:
            stats['overruns'] += 1

    # ---------------------------------------------------------------------- outputs
    def publish_state(self, republish=False):
        # /joint_states first: the controller computes its answer while the plant publishes
        # the rest (the critical path of a lock step is one publish long on each side)
        now = time.monotonic()
        s = self.state
        images = self.images
        images.fill_joint(s, self.period_ns)
        self.joint_pub.publish(images.joint.to_bytes())
        images.fill_tool(s)
        self.pose_pub.publish(images.pose.to_bytes())
        self.twist_pub.publish(images.twist.to_bytes())
        if self.clock_wanted:
            self.clock_pub.publish(images.clock.to_bytes())
        self.last_publish = now
        if not republish:
            self.state_time = now
            if self.mode == 'realtime':
                self.publish_times[s.step_index] = now
                self.publish_times.pop(s.step_index - 1000, None)

    def _progress(self):
        if self.final_step and self.k * 10 >= self.next_progress * self.final_step:
            while self.k * 10 >= self.next_progress * self.final_step:
                self.next_progress += 1
            wall = time.monotonic() - (self.clock_started or self.started)
            self.get_logger().info('step %d/%d (%d %%), sim %.3f s, wall %.2f s (%.2f sim s '
                                   'per wall s)' % (self.k, self.final_step,
                                                    100 * self.k // self.final_step,
                                                    self.k * self.T, wall,
                                                    self.k * self.T / max(wall, 1e-9)))

    def _values(self):
        st = self.stats
        values = [('mode', self.mode), ('phase', self.phase), ('step', self.k),
                  ('final_step', self.final_step), ('sim_time', '%.6f' % (self.k * self.T))]
        values += [(name, st[name]) for name in sorted(st)]
        if not self.lockstep:
            values += [('deadline_misses', st['late'] + st['missing']),
                       ('deadline_miss_limit', '%g' % self.deadline_miss_limit),
                       ('deadline_misses_allowed', self.allowed_misses
                        if self.allowed_misses is not None else ''),
                       ('worst_lag_ms', '%.3f' % (self.worst_lag * 1e3))]
        values += [('rejected.' + code, n) for code, n in sorted(self.reject_codes.items())]
        if self.latencies:
            lat = np.array(self.latencies[-10000:]) * 1e3
            values += [('latency_ms.mean', '%.3f' % lat.mean()),
                       ('latency_ms.p50', '%.3f' % np.percentile(lat, 50)),
                       ('latency_ms.p99', '%.3f' % np.percentile(lat, 99)),
                       ('latency_ms.max', '%.3f' % lat.max())]
        values += [('max_effort.' + n, '%.3f' % e) for n, e in zip(AXIS_NAMES, self.max_effort)]
        if self.inputs is not None:
            values += self.inputs.diagnostic_values()
        return values

    def publish_diagnostics(self):
        msg = DiagnosticArray()
        msg.header.stamp = stamp_of_step(self.k, self.period_ns, msg.header.stamp)
        status = DiagnosticStatus()
        status.name = '%s: plant' % self.get_name()
        status.hardware_id = 'ompr_sim_plant'
        problems = self.stats['rejected'] + self.stats['late'] + self.stats['missing']
        if self.inputs is not None:
            problems += self.inputs.dropped() + sum(self.inputs.rejected.values())
        if self.exit_code not in (None, 0):
            status.level = DiagnosticStatus.ERROR
            status.message = 'stopped on a fault'
        elif problems:
            status.level = DiagnosticStatus.WARN
            status.message = '%d command problem(s)' % problems
        else:
            status.level = DiagnosticStatus.OK
            status.message = self.phase
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in self._values()]
        msg.status = [status]
        self.diag_pub.publish(msg)

    def raise_fault(self, code, text, severity, k=None):
        fault = Fault()
        stamp_of_step(self.k if k is None else k, self.period_ns, fault.header.stamp)
        fault.node = self.get_name()
        fault.severity = severity
        fault.code = code
        fault.message = text
        fault.step_index = int(self.k if k is None else k)
        self.fault_pub.publish(fault)
        self.fault_codes.add(code)

    # ---------------------------------------------------------------------- the end
    def _summary(self):
        wall = time.monotonic() - (self.clock_started or self.started or self.created)
        st = self.stats
        text = ('%d steps (%.3f s sim) in %.2f s wall (%.2f sim s per wall s); commands %d, '
                'applied %d, rejected %d, ignored (older) %d, republished states %d'
                % (self.k, self.k * self.T, wall, self.k * self.T / max(wall, 1e-9),
                   st['commands'], st['applied'], st['rejected'], st['ignored_old'],
                   st['republished']))
        if self.mode == 'realtime':
            text += '; late %d, missing %d, stale %d, held %d, overruns %d' % (
                st['late'], st['missing'], st['stale'], st['held'], st['overruns'])
            if self.latencies:
                lat = np.array(self.latencies) * 1e3
                text += ('; command latency mean %.3f ms, p50 %.3f ms, p99 %.3f ms, max %.3f '
                         'ms' % (lat.mean(), np.percentile(lat, 50), np.percentile(lat, 99),
                                 lat.max()))
            text += '; worst lateness %d steps, worst lag behind the wall clock %.3f ms' % (
                st['worst_late_steps'], self.worst_lag * 1e3)
        text += '; max |effort| %s' % np.array2string(self.max_effort, precision=1)
        return text

    def finish(self):
        self.phase = _DONE
        if self.step_timer is not None:
            self.step_timer.cancel()
        self.exit_code = 0
        self.publish_diagnostics()
        self.get_logger().info('run complete: %s' % self._summary())
        self.done = True

    def deliver_pending(self, timeout=2.0):
        """Before exiting: wait until every subscriber acknowledged what was published
        (reliable topics), so the final state and any fault reach the recorder."""
        deadline = Duration(seconds=timeout)
        for publisher in (self.joint_pub, self.pose_pub, self.twist_pub, self.fault_pub,
                          self.diag_pub):
            publisher.wait_for_all_acked(deadline)

    def fail(self, code, text, brake=True):
        """A fatal fault: brake to rest (publishing the braked state), Fault, exit 1."""
        if brake and self.phase == _RUNNING:
            self.plant.brake()
            steps = max(1, int(math.ceil(self.brake_time / self.T)))
            for _ in range(steps):
                self.plant.step(None, out=self.state)
                if np.all(np.abs(self.state.true_velocity) < 1e-6):
                    break
            self.k = self.state.step_index
            self.publish_state()
            text += ' (braked to rest at step %d)' % self.k
        self.phase = _DONE
        if self.step_timer is not None:
            self.step_timer.cancel()
        self.exit_code = 1
        self.get_logger().error('%s: %s' % (code, text))
        self.raise_fault(code, text, Fault.SEVERITY_STOP)
        self.publish_diagnostics()
        self.get_logger().error('run stopped (%s): %s' % (code, self._summary()))
        self.done = True


def main(args=None):
    """Run the node until the run ends (exit 0), a fault stops it (exit 1) or a bad
    configuration (exit 2: also an unknown parameter). Ctrl-C and SIGTERM end it cleanly
    with exit 0. The executor is node_runner.make_executor's (EventsExecutor)."""
    return run_node(ServoPlantNode, NODE_NAME, args=args, config_errors=(RobotConfigError,))


if __name__ == '__main__':
    sys.exit(main())
