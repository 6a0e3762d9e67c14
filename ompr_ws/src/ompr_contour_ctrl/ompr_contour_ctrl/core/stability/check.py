"""The stability verdicts: one sample of the sampled cross-coupled loop
(`analyse_sample`: eigenvalues, margins at the compensation input, eq. 54 Lyapunov), a
strategy along a path (`analyse_strategy`), the start-up check of ContourController
(`check_gains`: an unstable gain set raises StabilityError) and the whole report
(`stability_report`, the stability_report CLI). Pure numpy/scipy.
"""

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.servo_model import continuous_matrices

from .branch import analyse_branch
from .loop import N_LEGS, LoopModel, loop_model, sample_indices
from .margins import (STABLE_TOL, LyapunovResult, Margins, complex_list, gain_sweep,
                      json_number, loci_margins, lyapunov)

__all__ = ['StabilityError', 'SampleAnalysis', 'analyse_sample', 'StrategyAnalysis',
           'analyse_strategy', 'check_gains', 'stability_report']


class StabilityError(ValueError):
    """An unstable gain set: names the strategy, the gain set, the sample and the eigenvalue."""

    def __init__(self, message, strategy=None, gain_set=None, sample_index=None, time=None,
                 eigenvalue=None, spectral_radius=None):
        super().__init__(message)
        self.strategy = strategy
        self.gain_set = gain_set
        self.sample_index = sample_index
        self.time = time
        self.eigenvalue = eigenvalue
        self.spectral_radius = spectral_radius


# ------------------------------------------------------------------------------------------
# Analysis of one sample and of a strategy along a path
# ------------------------------------------------------------------------------------------

@dataclass
class SampleAnalysis:
    index: int
    time: float
    eigenvalues: np.ndarray              # of the sampled closed loop (z-plane)
    spectral_radius: float
    continuous_max_real: float           # max Re of the continuous counterpart's eigenvalues
    stable: bool
    gain_margin_upper: float = math.inf  # smallest k > 1 with spectral radius >= 1
    gain_margin_lower: float = 0.0       # largest k < 1 with spectral radius >= 1 (0: none)
    loci: Optional[Margins] = None       # characteristic loci of L(e^{jwT}) (uniform gain/phase)
    return_difference_min: float = math.nan   # min_w sigma_min(I + L)
    return_difference_frequency: float = math.nan
    disk_gain_margin: tuple = (0.0, math.inf)  # guaranteed independent per-channel factors
    disk_phase_margin: float = math.nan  # deg, guaranteed
    lyapunov_discrete: Optional[LyapunovResult] = None
    lyapunov_continuous: Optional[LyapunovResult] = None

    def as_dict(self, eigenvalues=True):
        d = {'index': self.index, 'time': self.time, 'spectral_radius': self.spectral_radius,
             'continuous_max_real': self.continuous_max_real, 'stable': self.stable,
             'gain_margin_upper': json_number(self.gain_margin_upper),
             'gain_margin_lower': json_number(self.gain_margin_lower),
             'loci': self.loci.as_dict() if self.loci else None,
             'return_difference_min': json_number(self.return_difference_min),
             'return_difference_frequency': json_number(self.return_difference_frequency),
             'disk_gain_margin': [json_number(v) for v in self.disk_gain_margin],
             'disk_phase_margin': json_number(self.disk_phase_margin),
             'lyapunov_discrete': (self.lyapunov_discrete.as_dict()
                                   if self.lyapunov_discrete else None),
             'lyapunov_continuous': (self.lyapunov_continuous.as_dict()
                                     if self.lyapunov_continuous else None)}
        if eigenvalues:
            d['eigenvalues'] = complex_list(self.eigenvalues)
        return d


def analyse_sample(model: LoopModel, margins: bool = True,
                   lyapunov_check: bool = True) -> SampleAnalysis:
    """The verdict on the sampled closed loop at one reference sample.

    Eigenvalues and spectral radius of A_cl (stable below 1 - STABLE_TOL), the continuous
    counterpart's largest real part; with cross-coupling and `margins`, the compensation
    gain sweep, the characteristic loci margins and the disk margins from the minimum
    return difference alpha (gain [1/(1+alpha), 1/(1-alpha)], phase 2 asin(alpha/2));
    with `lyapunov_check`, eq. (54) for both closed loops.

    Parameters
    ----------
    model : LoopModel
    margins, lyapunov_check : bool

    Returns
    -------
    SampleAnalysis
    """
    Acl = model.closed_loop_discrete()
    eig = np.linalg.eigvals(Acl)
    rho = float(np.max(np.abs(eig)))
    Acont = model.closed_loop_continuous()
    cmax = float(np.max(np.linalg.eigvals(Acont).real))
    out = SampleAnalysis(index=model.index, time=model.time, eigenvalues=eig,
                         spectral_radius=rho, continuous_max_real=cmax,
                         stable=bool(rho < 1.0 - STABLE_TOL))
    if margins and model.cross_coupling:
        out.gain_margin_upper, out.gain_margin_lower = gain_sweep(model)
        out.loci, alpha, walpha = loci_margins(model)
        out.return_difference_min, out.return_difference_frequency = alpha, walpha
        if alpha < 1.0:
            out.disk_gain_margin = (1.0 / (1.0 + alpha), 1.0 / (1.0 - alpha))
        else:
            out.disk_gain_margin = (1.0 / (1.0 + alpha), math.inf)
        out.disk_phase_margin = math.degrees(2.0 * math.asin(min(alpha, 2.0) / 2.0))
    if lyapunov_check:
        out.lyapunov_discrete = lyapunov(Acl, discrete=True)
        out.lyapunov_continuous = lyapunov(Acont, discrete=False)
    return out


@dataclass
class StrategyAnalysis:
    strategy: str
    gain_set: str
    cross_coupling: bool
    gains: dict
    samples: list = field(default_factory=list)

    @property
    def stable(self):
        return all(s.stable for s in self.samples)

    @property
    def worst(self):
        """The worst values along the path (each with its sample index)."""
        s = self.samples
        if not s:
            return {}
        pick = {
            'spectral_radius': max(s, key=lambda a: a.spectral_radius),
            'continuous_max_real': max(s, key=lambda a: a.continuous_max_real),
        }
        out = {k: {'value': getattr(v, k), 'index': v.index, 'time': v.time}
               for k, v in pick.items()}
        if self.cross_coupling and s[0].loci is not None:
            for key, get in (('gain_margin_upper', lambda a: a.gain_margin_upper),
                             ('loci_gain_margin', lambda a: a.loci.gain_margin),
                             ('loci_phase_margin', lambda a: a.loci.phase_margin),
                             ('return_difference_min', lambda a: a.return_difference_min),
                             ('disk_phase_margin', lambda a: a.disk_phase_margin)):
                a = min(s, key=get)
                out[key] = {'value': get(a), 'index': a.index, 'time': a.time}
            a = max(s, key=lambda a: a.gain_margin_lower)
            out['gain_margin_lower'] = {'value': a.gain_margin_lower, 'index': a.index,
                                        'time': a.time}
            a = min(s, key=lambda a: a.loci.gain_crossover
                    if math.isfinite(a.loci.gain_crossover) else math.inf)
            out['crossover'] = {'value': a.loci.gain_crossover, 'index': a.index,
                                'time': a.time}
        for kind in ('lyapunov_discrete', 'lyapunov_continuous'):
            if getattr(s[0], kind) is not None:
                a = min(s, key=lambda a: getattr(a, kind).min_eigenvalue)
                r = getattr(a, kind)
                out[kind + '_min_eigenvalue'] = {'value': r.min_eigenvalue, 'index': a.index,
                                                 'time': a.time,
                                                 'positive_definite': all(
                                                     getattr(b, kind).positive_definite
                                                     for b in s)}
        return out

    def as_dict(self, eigenvalues=False):
        worst = {k: {kk: (json_number(vv) if isinstance(vv, float) else vv)
                     for kk, vv in v.items()}
                 for k, v in self.worst.items()}
        return {'strategy': self.strategy, 'gain_set': self.gain_set,
                'cross_coupling': self.cross_coupling, 'gains': self.gains,
                'stable': self.stable, 'worst': worst,
                'samples': [a.as_dict(eigenvalues) for a in self.samples]}


def _gain_set(config, strategy):
    strat = config.strategy(strategy) if isinstance(strategy, str) else strategy
    if strat.parameters is not None:           # a registry strategy's own parameters
        return '%s: strategy_parameters.%s' % (config.source, strat.name)
    key = 'strategies.%s' % strat.name
    if strat.cross_coupling:
        key += '.cross_coupling_controller'
    return '%s: %s' % (config.source, key)


def _gains_dict(strat):
    g = strat.cross_coupling_controller
    d = {'speed_feedforward_gain': strat.speed_feedforward_gain,
         'torque_feedforward': strat.torque_feedforward}
    if g is not None:
        d.update(kp=g.kp, ki=g.ki, kd=g.kd, derivative_filter_time=g.derivative_filter_time,
                 output_limit=g.output_limit)
    return d


def analyse_strategy(robot_model, config, strategy: str, reference, control_period: float,
                     samples: int = 25, margins: bool = True, lyapunov_check: bool = True,
                     robot: OmprRobot = None, delay: int = 0, operating_error=None,
                     indices=None) -> StrategyAnalysis:
    """analyse_sample of one strategy at `samples` evenly spread reference samples (or at
    `indices`); arguments as loop_model's. Returns a StrategyAnalysis."""
    strat = config.strategy(strategy)
    idx = sample_indices(reference.sample_count, samples) if indices is None else indices
    models = loop_model(robot_model, config, strat, reference, control_period, idx,
                        robot=robot, delay=delay, operating_error=operating_error)
    result = StrategyAnalysis(strategy=strat.name, gain_set=_gain_set(config, strat.name),
                              cross_coupling=strat.cross_coupling, gains=_gains_dict(strat))
    for m in models:
        result.samples.append(analyse_sample(m, margins=margins,
                                             lyapunov_check=lyapunov_check))
    return result


# ------------------------------------------------------------------------------------------
# Start-up check and the whole report
# ------------------------------------------------------------------------------------------

def _branch_loads(robot_model, reference, robot):
    """Load mass of each axis as the plant takes it: M_q(i,i) at the first reference pose
    for the legs (P10), the head load inertia for the heads."""
    constants = list(robot_model.servo)
    r2 = reference.platform_position[:1]
    Mq, _, _ = robot.dynamics.leg_space_terms(r2, np.zeros((1, 3)))
    loads = [float(np.asarray(Mq).reshape(-1, 3, 3)[0][i, i]) for i in range(N_LEGS)]
    loads += [c.load_inertia for c in constants[N_LEGS:]]
    return constants, loads


def check_gains(robot_model, config, strategy: str, reference, control_period: float,
                samples: int = 5, robot: OmprRobot = None) -> float:
    """Refuse an unstable gain set (StabilityError, a ValueError) before a run starts.

    Checks every axis's single branch (continuous closed-loop poles, Re < 0) and the
    sampled cross-coupled loop of the legs at `samples` evenly spread reference samples
    (spectral radius < 1, assumption S8).

    Parameters
    ----------
    robot_model : RobotModel
    config : ControllerConfig
    strategy : str or StrategyConfig
        A Fig. 7 strategy's name, or a StrategyConfig standing for another strategy's
        loop linearised at zero error (e.g. the variable-gain cross-coupling's).
    reference : JointSamples
        The joint reference with its task reference.
    control_period : float, s
    samples : int
    robot : OmprRobot, optional

    Returns
    -------
    float
        The largest spectral radius found.

    Raises
    ------
    StabilityError
        Naming the strategy, the gain set, the sample and the eigenvalue.
    """
    robot = robot or OmprRobot(robot_model)
    strat = config.strategy(strategy) if isinstance(strategy, str) else strategy
    gain_set = _gain_set(config, strat)
    constants, loads = _branch_loads(robot_model, reference, robot)
    for c, load in zip(constants, loads):
        A, _ = continuous_matrices(c, load, c.viscous_friction)
        poles = np.linalg.eigvals(A)
        worst = poles[np.argmax(poles.real)]
        if not worst.real < -STABLE_TOL * np.abs(poles).max():
            raise StabilityError(
                'strategy %r: the servo loops of axis %s (robot %s, servo gains K_p=%g, '
                'K_pv=%g, tau_v=%g, K_pl=%g, tau_l=%g) are unstable alone: closed-loop pole '
                '%s with Re >= 0' % (strat.name, c.axis, robot_model.source, c.K_p, c.K_pv,
                                     c.tau_v, c.K_pl, c.tau_l, _fmt_complex(worst)),
                strategy=strat.name, gain_set='%s: servo.%s' % (robot_model.source, c.axis),
                eigenvalue=complex(worst))
    idx = sample_indices(reference.sample_count, samples)
    models = loop_model(robot_model, config, strat, reference, control_period, idx,
                        robot=robot)
    worst_rho = 0.0
    for m in models:
        eig = np.linalg.eigvals(m.closed_loop_discrete())
        j = int(np.argmax(np.abs(eig)))
        rho = float(abs(eig[j]))
        worst_rho = max(worst_rho, rho)
        if not rho < 1.0 - STABLE_TOL:
            raise StabilityError(
                'strategy %r is unstable with the gain set %s (%s) at control period %g s: '
                'the sampled closed loop (legs + G_c, linearised at reference sample %d, '
                't = %.3f s) has the eigenvalue %s, |z| = %.6g >= 1'
                % (strat.name, gain_set, _fmt_gains(strat), control_period, m.index, m.time,
                   _fmt_complex(eig[j]), rho),
                strategy=strat.name, gain_set=gain_set, sample_index=m.index, time=m.time,
                eigenvalue=complex(eig[j]), spectral_radius=rho)
    return worst_rho


def _fmt_complex(z):
    z = complex(z)
    return '%.6g%+.6gj' % (z.real, z.imag)


def _fmt_gains(strat):
    g = strat.cross_coupling_controller
    if g is None:
        return 'no cross-coupling'
    return 'kp=%g, ki=%g, kd=%g, derivative_filter_time=%g' % (
        g.kp, g.ki, g.kd, g.derivative_filter_time)


def stability_report(robot_model, config, reference, control_period: float,
                     strategies=None, samples: int = 25, inner_steps: int = 5,
                     margins: bool = True, delay: int = 0) -> dict:
    """The whole report as a plain dict: single branches (analyse_branch at the inner step
    T / inner_steps), then each strategy along the reference (analyse_strategy);
    JSON-friendly except for the `objects` entry (the analysis objects)."""
    robot = OmprRobot(robot_model)
    constants, loads = _branch_loads(robot_model, reference, robot)
    h = control_period / inner_steps
    branches = [analyse_branch(c, load, c.viscous_friction, inner_step=h, margins=margins)
                for c, load in zip(constants, loads)]
    names = list(config.strategies) if not strategies else list(strategies)
    results = [analyse_strategy(robot_model, config, name, reference, control_period,
                                samples=samples, margins=margins, robot=robot, delay=delay)
               for name in names]
    task = reference.task
    return {
        'robot_file': robot_model.source, 'gains_file': config.source,
        'path': getattr(task, 'path_name', '') if task is not None else '',
        'control_period': control_period, 'inner_step': h, 'delay_steps': int(delay),
        'reference_samples': reference.sample_count, 'analysed_samples': samples,
        'branches': [b.as_dict() for b in branches],
        'strategies': {r.strategy: r.as_dict() for r in results},
        'objects': {'branches': branches, 'strategies': results},
    }
