"""Contour error estimators, eqs. (29)-(35) and (39), judged against the exact path."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ompr_contour_ctrl.core import contour_error as ce
from ompr_contour_ctrl.core import estimator_study
from ompr_contour_ctrl.core.frenet import archimedean_curvature
from ompr_contour_ctrl.core.trajectories import plan_trajectory

finite = st.floats(-5e-3, 5e-3, allow_nan=False)


@pytest.fixture(scope='module')
def spiral():
    return plan_trajectory('spiral')


def _lagged(plan, u_ref, lag, lateral=0.0, dz=0.0):
    """Reference frame at u_ref and an actual point `lag` (m of arc) behind it, moved by
    `lateral` along the in-plane normal (positive: away from the centre of curvature)."""
    path = plan.path
    u_ref = np.atleast_1d(u_ref)
    s = path.arc_length(u_ref) - lag
    u_act = path.parameter_at(s)
    frames_a = path.frames(u_act)
    actual = path.point(u_act) - np.atleast_1d(lateral)[:, None] * frames_a.normal \
        + [0.0, 0.0, dz]
    frames = path.frames(u_ref)
    return actual, path.point(u_ref), frames


def test_osculating_circle_is_exact_on_a_circle(arc_plan):
    rng = np.random.default_rng(3)
    count = 400
    u_ref = rng.uniform(0.1, arc_plan.path.u_end - 0.1, count)
    lag = rng.uniform(-0.02, 0.02, count)
    lateral = rng.uniform(-2e-3, 2e-3, count)
    dz = rng.uniform(-1e-3, 1e-3, count)
    actual, reference, frames = _lagged(arc_plan, u_ref, lag, lateral, 0.0)
    actual = actual + dz[:, None] * [0, 0, 1]
    args = (actual, reference, frames.tangent, frames.normal, frames.binormal,
            frames.curvature_radius)
    osc = ce.estimate(*args)
    exact = ce.estimate(*args, estimator='exact', path=arc_plan.path)
    np.testing.assert_allclose(osc.error_world, exact.error_world, atol=1e-14)
    np.testing.assert_allclose(osc.magnitude, np.hypot(lateral, dz), atol=1e-14)
    np.testing.assert_allclose(osc.error_frenet, exact.error_frenet, atol=1e-14)
    # the tangential estimate is not (it sees the chord height of the lag)
    tan = ce.estimate(*args, estimator='tangential')
    assert np.max(np.abs(tan.magnitude - exact.magnitude)) > 1e-4


@pytest.mark.parametrize('theta', [0.5, 1.0, 2.0 * math.pi, 4.0 * math.pi, 5.0 * math.pi])
def test_tangential_error_is_et2_over_2rho_on_the_spiral(spiral, theta):
    """A point on the paper's spiral lagging by e_t: the tangential estimate reports
    e_t^2 / (2 rho) (its error, the exact contour error being 0) to leading order."""
    rho = 1.0 / float(archimedean_curvature(spiral.path.curve.a, theta))
    lags = rho * np.array([0.04, 0.02, 0.01, 0.005, 0.0025])
    relative = []
    for lag in lags:
        actual, reference, frames = _lagged(spiral, theta, lag)
        args = (actual, reference, frames.tangent, frames.normal, frames.binormal,
                frames.curvature_radius)
        exact = ce.estimate(*args, estimator='exact', path=spiral.path).magnitude[0]
        assert exact < 1e-15
        tan = ce.estimate(*args, estimator='tangential').magnitude[0]
        e_t = ce.frenet_components(actual - reference, frames.tangent, frames.normal,
                                   frames.binormal)[0, 0]
        prediction = e_t * e_t / (2.0 * rho)
        relative.append(abs((tan - exact) - prediction) / prediction)
    relative = np.array(relative)
    # leading order: the relative deviation is O(e_t / rho) and goes to zero with the lag
    assert np.all(relative <= 2.0 * lags / rho)
    assert relative[-1] < 0.2 * relative[0]


def test_osculating_circle_error_is_third_order_on_the_spiral(spiral):
    theta = 1.0
    errors = []
    for lag in (4e-3, 2e-3, 1e-3, 5e-4):
        actual, reference, frames = _lagged(spiral, theta, lag, lateral=1e-4)
        args = (actual, reference, frames.tangent, frames.normal, frames.binormal,
                frames.curvature_radius)
        exact = ce.estimate(*args, estimator='exact', path=spiral.path)
        osc = ce.estimate(*args)
        errors.append(float(np.linalg.norm(osc.error_world - exact.error_world)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 8.0, rtol=0.2)        # halving the lag: / 2^3


def test_straight_reference_osculating_equals_tangential():
    e = np.array([[1e-3, -2e-4, 3e-5], [-5e-3, 4e-3, 0.0]])
    osc = ce.osculating_circle(e, [np.inf, np.inf])
    np.testing.assert_array_equal(osc, ce.tangential(e))
    # continuous toward rho = inf, and eq. (35) agrees where it is well conditioned
    for rho in (1e3, 1e6, 1e9):
        np.testing.assert_allclose(ce.osculating_circle(e, [rho, rho]), ce.tangential(e),
                                   atol=5e-3 ** 2 / rho * 2)
    np.testing.assert_allclose(ce.osculating_circle(e, [0.2, 0.05]),
                               ce.eq35_direct(e, np.array([0.2, 0.05])), atol=1e-16)


@settings(max_examples=300, deadline=None)
@given(et=finite, en=finite, eb=finite, rho=st.floats(1e-3, 1e3))
def test_stable_form_equals_eq35_and_eq39(et, en, eb, rho):
    assume(math.hypot(et, en - rho) > 1e-9 * rho)       # not at the centre of curvature
    e = np.array([[et, en, eb]])
    stable = ce.osculating_circle(e, [rho])
    direct = ce.eq35_direct(e, np.array([rho]))
    # (eq. 35 as printed cancels in rho / d - 1, d the distance to the centre of
    # curvature: its rounding is ~1e-16 |e| rho / d, large near the centre; e.g. rho = en =
    # 1 mm, et = 8e-11 m gave 1.8e-12 m)
    d = math.hypot(et, en - rho)
    np.testing.assert_allclose(stable, direct, atol=1e-15 + 1e-15 * rho * max(1.0, rho / d))
    # eq. (39): eps = K E_F + delta, K = diag(H, H, -1), delta = (0, -H rho, 0)
    h, h_rho, _ = ce.osculating_gain(e, [rho])
    k = np.diag([h[0], h[0], -1.0])
    np.testing.assert_allclose(k @ e[0] + [0.0, -h_rho[0], 0.0], stable[0], atol=1e-15)
    assert h_rho[0] == pytest.approx(h[0] * rho, rel=1e-9, abs=1e-18)
    # eps points from A to a point of the osculating circle, which is the nearest one
    nearest = e[0] + stable[0]
    assert nearest[2] == pytest.approx(0.0, abs=1e-18)
    assert math.hypot(nearest[0], nearest[1] - rho) == pytest.approx(rho, rel=1e-12)


@settings(max_examples=300, deadline=None)
@given(e=st.tuples(finite, finite, finite), angle=st.floats(0, 2 * math.pi),
       tilt=st.floats(-0.5, 0.5), rho=st.one_of(st.floats(1e-3, 1e3), st.just(math.inf)))
def test_single_sample_matches_vectorised(e, angle, tilt, rho):
    t = np.array([math.cos(angle), math.sin(angle), 0.0])
    n = np.array([-math.sin(angle) * math.cos(tilt), math.cos(angle) * math.cos(tilt),
                  math.sin(tilt)])
    b = np.cross(t, n)
    vector = ce.estimate(np.array([e]), np.zeros((1, 3)), t[None], n[None], b[None],
                         np.array([rho]))
    frenet_1, world_1 = ce.osculating_circle_1(e, tuple(t), tuple(n), tuple(b), rho)
    np.testing.assert_allclose(frenet_1, vector.error_frenet[0], atol=1e-18)
    np.testing.assert_allclose(world_1, vector.error_world[0], atol=1e-18)
    tan = ce.estimate(np.array([e]), np.zeros((1, 3)), t[None], n[None], b[None],
                      np.array([rho]), estimator='tangential')
    frenet_t, world_t = ce.tangential_1(e, tuple(t), tuple(n), tuple(b))
    np.testing.assert_allclose(frenet_t, tan.error_frenet[0], atol=1e-18)
    np.testing.assert_allclose(world_t, tan.error_world[0], atol=1e-18)
    assert all(isinstance(v, float) for v in frenet_1 + world_1)


def test_centre_of_curvature_gives_no_nan():
    rho = 0.2
    e = np.array([[0.0, rho, 0.0]])
    eps = ce.osculating_circle(e, [rho])
    assert np.all(np.isfinite(eps))
    np.testing.assert_allclose(np.linalg.norm(eps), rho)
    frenet_1, _ = ce.osculating_circle_1((0.0, rho, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                         (0.0, 0.0, 1.0), rho)
    assert all(math.isfinite(v) for v in frenet_1)


def test_frenet_world_round_trip(arc_plan):
    s = arc_plan.samples
    rng = np.random.default_rng(5)
    vectors = rng.normal(size=(s.sample_count, 3))
    components = ce.frenet_components(vectors, s.tangent, s.normal, s.binormal)
    np.testing.assert_allclose(ce.world_vectors(components, s.tangent, s.normal, s.binormal),
                               vectors, atol=1e-14)


def test_estimate_samples_and_in_plane_magnitude(spiral):
    s = spiral.samples
    rng = np.random.default_rng(11)
    lateral = rng.uniform(-1e-4, 1e-4, s.sample_count)
    actual = s.position + lateral[:, None] * s.normal + [0.0, 0.0, 2e-4]   # Z error too
    for estimator in ('tangential', 'osculating_circle'):
        result = ce.estimate_samples(actual, s, estimator)
        np.testing.assert_allclose(result.in_plane_magnitude, np.abs(lateral), atol=1e-15)
        np.testing.assert_allclose(result.magnitude, np.hypot(lateral, 2e-4), atol=1e-15)
    exact = ce.estimate_samples(actual, s, 'exact', path=spiral.path)
    np.testing.assert_allclose(exact.in_plane_magnitude, np.abs(lateral), atol=1e-15)
    windowed = ce.estimate_samples(actual, s, 'exact', path=spiral.path, window=0.01)
    np.testing.assert_allclose(windowed.error_world, exact.error_world, atol=1e-15)
    with pytest.raises(ValueError):
        ce.estimate_samples(actual, s, 'exact')
    with pytest.raises(ValueError):
        ce.estimate_samples(actual, s, 'parabolic')


def test_estimator_study_generates_the_tables():
    text = estimator_study.document(with_timings=False)
    for heading in ('## 1. Pure lag', '## 2. Lag plus', '## 3. Vector error'):
        assert heading in text
    assert text.count('| spiral eq. (57)') == 3 * len(estimator_study.SPIRAL_THETAS)
    assert 'circle R 200 mm' in text and '| line | inf |' in text


def test_estimator_document_is_in_the_repository(repo_root):
    doc = repo_root / 'docs' / 'contour_error_estimators.md'
    text = doc.read_text()
    assert 'python -m ompr_contour_ctrl.core.estimator_study' in text
    assert '## 1. Pure lag' in text and '## Cost per estimate' in text
