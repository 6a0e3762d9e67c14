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
Real time: a steady wall-clock timer at T steps the plant with the latest command; late,
missing and stale commands are counted (/diagnostics, log); a command older than
stale_command_limit makes the plant hold (brake) until fresh commands come again.
Commands with NaN/Inf, a wrong size, an unknown mode or a future step index, and bytes
that are no ServoCommand at all, are rejected and logged, never applied; older step
indices are ignored.
"""

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ompr_kinematics.conversions import msg_to_joint_samples
from ompr_kinematics.core.robot_model import AXIS_NAMES, RobotConfigError, load_robot
from ompr_kinematics.ros_common import (CLOCK_QOS, DIAGNOSTICS_QOS, FAULT_QOS, LATCHED,
                                        STREAM, check_parameters, run_node)
from ompr_msgs.msg import Fault, JointReference, ServoCommand

from ..conversions import (ServoCommandReader, StateImages, read_servo_command_bytes,
                           stamp_of_step)
from ..core.plant import CommandError, PlantOptions, PlantState, ServoPlant

NODE_NAME = 'servo_plant'
JOINT_REFERENCE_TOPIC = '/ompr/joint_reference'
COMMAND_TOPIC = '/ompr/servo_command'
JOINT_STATE_TOPIC = '/joint_states'
TOOL_POSE_TOPIC = '/ompr/tool_pose'
TOOL_TWIST_TOPIC = '/ompr/tool_twist'
CLOCK_TOPIC = '/clock'
FAULT_TOPIC = '/ompr/fault'
DIAGNOSTICS_TOPIC = '/diagnostics'

_WAITING, _RUNNING, _DONE = 'waiting', 'running', 'done'
_ARRAY_OPTIONS = {
    'encoder_resolution': (0.0, 'm (legs) / rad (heads) per encoder count; 0: no quantisation'),
    'position_noise_std': (0.0, 'measured position noise, m / rad (white Gaussian)'),
    'velocity_noise_std': (0.0, 'measured velocity noise, m/s / rad/s'),
    'disturbance_force': (0.0, 'constant load disturbance, N (legs) / N*m (heads)'),
    'disturbance_std': (0.0, 'random load disturbance per period, N / N*m'),
    'disturbance_amplitude': (0.0, 'sinusoidal load disturbance amplitude, N / N*m'),
    'disturbance_frequency': (0.0, 'sinusoidal load disturbance frequency, Hz'),
    'friction_scale': (1.0, 'plant / nominal Coulomb and viscous friction per axis'),
    'friction_velocity': (1e-3, 'Coulomb friction regularisation F_c tanh(v / v_s), m/s / rad/s'),
    # fidelity (docs/assumptions.md P17): the prototype profile's elastic transmission
    'transmission_stiffness': (0.0, 'transmission stiffness after the motor encoder, N/m (legs) '
                                    '/ N*m/rad (heads); 0: rigid'),
}

# Every parameter the node declares (prepare_run checks parameter files against it before
# any node starts; tests/node/test_unknown_parameters.py keeps it in sync).
PARAMETER_NAMES = ('robot_file', 'mode', 'control_rate', 'inner_steps', 'dynamics_interval',
                   'command_timeout', 'startup_timeout', 'republish_period',
                   'expected_subscribers', 'settle_time', 'stale_command_limit', 'brake_time',
                   'diagnostics_period', 'seed', 'mass_scale', 'mismatch_std',
                   'command_latency') + tuple(_ARRAY_OPTIONS)


def _float_range(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi))]


def _int_range(lo, hi):
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


class ServoPlantNode(Node):
    """Thin adapter between ServoPlant (core) and the topics of the node graph."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare_parameters()
        p = self.get_parameter
        self.mode = p('mode').value
        if self.mode not in ('lockstep', 'realtime'):
            raise ValueError("parameter 'mode' must be 'lockstep' or 'realtime', got %r"
                             % self.mode)
        self.lockstep = self.mode == 'lockstep'
        rate = p('control_rate').value
        self.period_ns = int(round(1e9 / rate))
        if abs(self.period_ns * rate - 1e9) > 1e-3:
            raise ValueError("parameter 'control_rate': %g Hz is not a whole number of "
                             "nanoseconds per period" % rate)
        self.T = self.period_ns * 1e-9
        self.command_timeout = p('command_timeout').value
        self.startup_timeout = p('startup_timeout').value
        self.republish_period = p('republish_period').value
        self.expected_subscribers = p('expected_subscribers').value
        self.settle_time = p('settle_time').value
        self.stale_command_limit = p('stale_command_limit').value
        self.brake_time = p('brake_time').value
        options = PlantOptions(
            control_period=self.T, inner_steps=p('inner_steps').value, seed=p('seed').value,
            dynamics_interval=p('dynamics_interval').value,
            mass_scale=p('mass_scale').value, mismatch_std=p('mismatch_std').value,
            command_latency=p('command_latency').value,
            **{name: list(p(name).value) for name in _ARRAY_OPTIONS})
        robot_file = p('robot_file').value or None
        self.robot = load_robot(robot_file)
        self.plant = ServoPlant(self.robot, options)

        # preallocated serialized messages (the hot path writes into them and publishes
        # the bytes; commands are taken raw: no Python message objects per step)
        self.images = StateImages(serialize_message, AXIS_NAMES)
        self.state = PlantState()
        self.command_reader = ServoCommandReader()

        self.joint_pub = self.create_publisher(JointState, JOINT_STATE_TOPIC, STREAM)
        self.pose_pub = self.create_publisher(PoseStamped, TOOL_POSE_TOPIC, STREAM)
        self.twist_pub = self.create_publisher(TwistStamped, TOOL_TWIST_TOPIC, STREAM)
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS)
        self.fault_pub = self.create_publisher(Fault, FAULT_TOPIC, FAULT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              DIAGNOSTICS_QOS)
        self.create_subscription(JointReference, JOINT_REFERENCE_TOPIC, self.on_reference,
                                 LATCHED)
        self.create_subscription(ServoCommand, COMMAND_TOPIC, self.on_raw_command, STREAM,
                                 raw=True)
        # /clock goes out only while someone subscribes (use_sim_time nodes, the recorder):
        # checked on the tick timer, not per step
        self.clock_wanted = True

        # run state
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
                          republished=0, late=0, missing=0, stale=0, held=0, overruns=0)
        self.reject_codes = {}
        self.latencies = []
        self.publish_times = {}
        self.latest = None              # real time: the latest valid command
        self.latest_time = None
        self.holding = False
        self.fault_codes = set()
        self.max_effort = np.zeros(len(AXIS_NAMES))

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        tick = min(0.01, self.republish_period / 2.0, max(self.command_timeout / 10.0, 1e-3))
        self.create_timer(tick, self.on_tick, clock=steady)
        self.create_timer(p('diagnostics_period').value, self.publish_diagnostics, clock=steady)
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

    # ---------------------------------------------------------------------- parameters
    def _declare_parameters(self):
        d = self.declare_parameter
        d('robot_file', '', ParameterDescriptor(
            description='Robot description YAML (empty: the ompr_kinematics default)',
            read_only=True))
        d('mode', 'lockstep', ParameterDescriptor(
            description="'lockstep' (wait for the command of every step: deterministic) or "
                        "'realtime' (wall-clock period, latest command)", read_only=True))
        d('control_rate', 1000.0, ParameterDescriptor(
            description='Command/state exchange rate, Hz (a whole number of ns per period)',
            read_only=True, floating_point_range=_float_range(1.0, 20000.0)))
        d('inner_steps', 5, ParameterDescriptor(
            description='Inner integration steps per control period', read_only=True,
            integer_range=_int_range(1, 200)))
        d('dynamics_interval', 1, ParameterDescriptor(
            description='Evaluate the leg-space dynamics every this many periods',
            read_only=True, integer_range=_int_range(1, 100)))
        d('command_timeout', 5.0, ParameterDescriptor(
            description='Lock-step: seconds (wall) to wait for the command of a step before '
                        'the plant brakes, raises a fault and exits 1', read_only=True,
            floating_point_range=_float_range(0.001, 3600.0)))
        d('startup_timeout', 60.0, ParameterDescriptor(
            description='Seconds (wall) to wait for the joint reference and the subscribers '
                        '(0: forever)', read_only=True,
            floating_point_range=_float_range(0.0, 86400.0)))
        d('republish_period', 0.1, ParameterDescriptor(
            description='Lock-step: republish the waiting state this often, s (wall)',
            read_only=True, floating_point_range=_float_range(0.001, 60.0)))
        d('expected_subscribers', 1, ParameterDescriptor(
            description='Subscribers of /joint_states to wait for before state 0',
            read_only=True, integer_range=_int_range(0, 100)))
        d('settle_time', 0.5, ParameterDescriptor(
            description='Sim seconds simulated after the last reference sample',
            read_only=True, floating_point_range=_float_range(0.0, 3600.0)))
        d('stale_command_limit', 0.02, ParameterDescriptor(
            description='Real time: a latest command older than this (s of sim time) makes '
                        'the plant hold', read_only=True,
            floating_point_range=_float_range(0.0, 60.0)))
        d('brake_time', 2.0, ParameterDescriptor(
            description='On a fault: sim seconds at most to brake to rest', read_only=True,
            floating_point_range=_float_range(0.0, 60.0)))
        d('diagnostics_period', 1.0, ParameterDescriptor(
            description='Publish /diagnostics this often, s (wall)', read_only=True,
            floating_point_range=_float_range(0.01, 3600.0)))
        d('seed', 0, ParameterDescriptor(
            description='Seed of every random draw of the plant', read_only=True,
            integer_range=_int_range(0, 2 ** 31 - 1)))
        d('mass_scale', 1.0, ParameterDescriptor(
            description='Plant / nominal masses and inertias (mismatch)', read_only=True,
            floating_point_range=_float_range(0.1, 10.0)))
        d('mismatch_std', 0.0, ParameterDescriptor(
            description='Random (seeded) relative spread of mass and friction', read_only=True,
            floating_point_range=_float_range(0.0, 0.49)))
        d('command_latency', 0, ParameterDescriptor(             # fidelity, P18
            description='Control periods between a command and the drives applying it '
                        '(fieldbus and drive cycle; lock-step too)', read_only=True,
            integer_range=_int_range(0, 1000)))
        for name, (default, text) in _ARRAY_OPTIONS.items():
            d(name, [float(default)] * len(AXIS_NAMES), ParameterDescriptor(
                description=text + ' (5 values, %s)' % ', '.join(AXIS_NAMES),
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, read_only=True))

    # ---------------------------------------------------------------------- reference
    def on_reference(self, msg):
        if self.phase != _WAITING:
            self.get_logger().warn('a new joint reference during the run: ignored')
            return
        try:
            joints = msg_to_joint_samples(msg)
            if joints.sample_count < 1:
                raise ValueError('no samples')
            q0 = np.asarray(joints.position[0], dtype=float)
            if q0.shape != (len(AXIS_NAMES),) or not np.all(np.isfinite(q0)):
                raise ValueError('first pose %s is not 5 finite values' % (q0,))
        except (ValueError, KeyError, IndexError) as error:
            self.raise_fault('bad_reference', 'joint reference rejected: %s' % error,
                             Fault.SEVERITY_WARN)
            return
        self.q0 = q0
        self.reference_duration = float(joints.time[-1] - joints.time[0])
        self.final_step = int(math.ceil((self.reference_duration + self.settle_time)
                                        / self.T - 1e-9))
        self.get_logger().info(
            'joint reference: %d samples, %.3f s; the run is %d steps (%.3f s sim), start '
            'pose %s' % (joints.sample_count, self.reference_duration, self.final_step,
                         self.final_step * self.T, np.array2string(q0, precision=5)))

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
        if self.phase == _RUNNING and self.mode == 'lockstep':
            # The first command may take the controller's start-up (its own reference,
            # compiled kernels, discovery of the recorder): startup_timeout covers it.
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
        self.publish_state()
        self.get_logger().info('started at rest at the first reference pose: state 0 '
                               'published')
        if self.final_step == 0:
            self.finish()
        elif self.step_timer is not None:
            self.step_timer.reset()

    # ---------------------------------------------------------------------- commands
    def _reject(self, code, text, k):
        self.stats['rejected'] += 1
        count = self.reject_codes.get(code, 0) + 1
        self.reject_codes[code] = count
        if count <= 5 or count % 1000 == 0:
            self.get_logger().warn('command rejected (%s, #%d): %s' % (code, count, text))
        if count == 1:
            self.raise_fault(code, 'command rejected: %s' % text, Fault.SEVERITY_WARN, k)

    def on_raw_command(self, data):
        if self.phase != _RUNNING:
            return
        try:
            msg = read_servo_command_bytes(data)
        except RuntimeError as error:        # not a ServoCommand at all (rclpy's RMWError)
            self.stats['commands'] += 1
            self._reject('bad_command', 'malformed command (%d bytes: %s)' % (len(data), error),
                         self.k)
            return
        self.on_command(msg)

    def on_command(self, msg):
        """A ServoCommand, or a view of one (its arrays numpy, ompr_kinematics.wire)."""
        if self.phase != _RUNNING:
            return
        stats = self.stats
        stats['commands'] += 1
        idx = msg.step_index
        k = self.k
        if idx > k:
            self.stats['future'] += 1
            try:                       # a malformed one is named as such (it is never used)
                self.plant.check_command(self.command_reader.read(msg))
            except CommandError as error:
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
        command = self.command_reader.read(msg)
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
        if sent is not None:
            self.latencies.append(time.monotonic() - sent)
            if len(self.latencies) > 100000:
                del self.latencies[:50000]
        self.latest = command
        self.latest_time = time.monotonic()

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
        if self.phase != _RUNNING:
            return
        k = self.k
        command = self.latest
        if command is None:
            self.stats['missing'] += 1
        elif command.step_index < k:
            self.stats['late'] += 1
        if command is not None and (k - command.step_index) * self.T > \
                self.stale_command_limit:
            self.stats['stale'] += 1
            if not self.holding:
                self.raise_fault('stale_command', 'the latest command (step %d) is %d steps '
                                 'old at step %d (limit %g s): holding'
                                 % (command.step_index, k - command.step_index, k,
                                    self.stale_command_limit), Fault.SEVERITY_HOLD, k)
            self.holding = True
            command = None
        elif command is None:
            if not self.holding and k > 0:
                self.raise_fault('missing_command', 'no command at step %d: holding' % k,
                                 Fault.SEVERITY_HOLD, k)
            self.holding = True
        elif self.holding:
            self.holding = False
            self.get_logger().info('fresh commands again at step %d: running' % k)
        if command is None:
            self.stats['held'] += 1
        start = time.monotonic()
        self.advance(command)
        if time.monotonic() - start > self.T:
            self.stats['overruns'] += 1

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
            wall = time.monotonic() - self.started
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
        values += [('rejected.' + code, n) for code, n in sorted(self.reject_codes.items())]
        if self.latencies:
            lat = np.array(self.latencies[-10000:]) * 1e3
            values += [('latency_ms.mean', '%.3f' % lat.mean()),
                       ('latency_ms.p50', '%.3f' % np.percentile(lat, 50)),
                       ('latency_ms.p99', '%.3f' % np.percentile(lat, 99)),
                       ('latency_ms.max', '%.3f' % lat.max())]
        values += [('max_effort.' + n, '%.3f' % e) for n, e in zip(AXIS_NAMES, self.max_effort)]
        return values

    def publish_diagnostics(self):
        msg = DiagnosticArray()
        msg.header.stamp = stamp_of_step(self.k, self.period_ns, msg.header.stamp)
        status = DiagnosticStatus()
        status.name = '%s: plant' % self.get_name()
        status.hardware_id = 'ompr_sim_plant'
        problems = self.stats['rejected'] + self.stats['stale'] + self.stats['missing']
        if self.exit_code not in (None, 0):
            status.level = DiagnosticStatus.ERROR
            status.message = 'stopped on a fault'
        elif problems or self.holding:
            status.level = DiagnosticStatus.WARN
            status.message = 'holding' if self.holding else '%d command problem(s)' % problems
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
        wall = time.monotonic() - (self.started or self.created)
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
        self.get_logger().error('run stopped: %s' % self._summary())
        self.done = True


def main(args=None):
    """Run the node until the run ends (exit 0), a fault stops it (exit 1) or a bad
    configuration (exit 2: also an unknown parameter). Ctrl-C and SIGTERM end it cleanly
    with exit 0. The executor is ros_common.make_executor's (EventsExecutor)."""
    return run_node(ServoPlantNode, NODE_NAME, args=args, config_errors=(RobotConfigError,))


if __name__ == '__main__':
    sys.exit(main())
