import numpy as np
import pytest

from manta.plan.bspline import SplineBasis, control_count, control_stations, sample_count
from manta.plan.cross_section import CrossSections
from manta.plan.refine_lower import ArmModel, LowerProblem, directional_manipulability, select_knots
from manta.plan.refine_params import Ablation, RefinementParams
from manta.plan.refine_upper import CorridorReference, UpperProblem

from .test_refine_fixtures import e2, e2_passage, e2_query, uvms


def _problems(ablation=None):
    ablation = ablation or Ablation()
    _, field = e2()
    passage = e2_passage()
    corridor = passage.primary
    p = RefinementParams()
    model = ArmModel(uvms())
    ref = CorridorReference.from_corridor(corridor, 0.0)
    n_c = control_count(corridor.length, len(corridor.anchors), p.n_c_min, p.n_c_max, p.delta_c)
    basis = SplineBasis.build(
        control_stations(ref.stations[ref.anchors], n_c, p.shoulder),
        sample_count(corridor.length, p.sample_spacing, 18, 160),
    )
    theta = basis.fit(ref.stations, ref.states)
    sections = CrossSections.build(field, ref.at(basis.u)[:, :3], ref.tangent(basis.u), 3.0)
    n = len(basis.u)
    knots = select_knots(n, np.full(n, 0.5), sections.narrow, p)
    start = np.asarray(e2_query().start)
    target = e2_query().target_position
    approach = np.asarray(e2_query().w_T_g)[:3, 2]
    q_goal = passage.basin.q_arm[corridor.terminal][:3]
    lower = LowerProblem(
        model,
        field,
        basis.B @ theta,
        model.q_transit,
        target,
        approach,
        p,
        ablation,
        sections,
        knots,
    )
    upper = UpperProblem(model, field, basis, ref, start, target, p, ablation, sections)
    rng = np.random.default_rng(0)
    z = np.linspace(model.q_transit[:3], q_goal, len(knots))
    z += rng.normal(scale=0.05, size=z.shape)
    return model, lower, upper, theta, z


def _fd(fun, x, eps=1e-6):
    g = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        a, b = x.copy(), x.copy()
        a[idx] += eps
        b[idx] -= eps
        g[idx] = (fun(a) - fun(b)) / (2 * eps)
    return g


def test_lower_objective_gradient_matches_finite_differences():
    _, lower, _, _, z = _problems()
    _, g = lower.evaluate(z)
    fd = _fd(lambda x: lower.evaluate(x)[0], z)
    np.testing.assert_allclose(g, fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def test_upper_objective_gradient_matches_finite_differences():
    _, lower, upper, theta, z = _problems()
    arm = lower.arm_samples(z)
    theta = theta + np.random.default_rng(1).normal(scale=0.03, size=theta.shape)
    _, g = upper.evaluate(theta, arm, arm)
    fd = _fd(lambda x: upper.evaluate(x, arm, arm)[0], theta)
    np.testing.assert_allclose(g, fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def test_manipulability_gradient_matches_finite_differences():
    model = ArmModel(uvms())
    v = np.array([0.6, 0.0, -0.8])

    def alpha(qa):
        q = model.configuration(np.zeros((1, 4)), qa[None], model.q_transit[3:])
        return directional_manipulability(model, model.forward(q), v)

    qa = np.array([3.0, 1.1, 2.5])
    _, g = alpha(qa)
    fd = _fd(lambda x: alpha(x)[0][0], qa)
    np.testing.assert_allclose(g[0], fd, atol=1e-6)


def test_lower_solve_reduces_the_objective_and_reaches_the_target():
    model, lower, _, _, z = _problems()
    before = lower.evaluate(z)[0]
    res = lower.solve(z, 60)
    assert res.value < before
    q = model.configuration(lower.base[-1:], res.arm[-1:, :3], res.arm[-1, 3:])
    assert np.linalg.norm(model.forward(q).tool[0] - lower.target) < 0.05
    np.testing.assert_allclose(res.arm[0], model.q_transit)  # knot 0 stays at the start


@pytest.mark.parametrize(
    "name, level, term",
    [
        ("upper_clearance", "up", "clearance"),
        ("arm_surrogate", "up", "surrogate"),
        ("cross_section", "low", "cross"),
        ("stow_smoothness", "low", "stow"),
        ("stow_smoothness", "low", "smooth"),
    ],
)
def test_ablation_switch_removes_its_term(name, level, term):
    for ablation, present in ((Ablation(), True), (Ablation.without(name), False)):
        _, lower, upper, theta, z = _problems(ablation)
        arm = lower.arm_samples(z)
        terms = (
            upper.evaluate(theta, arm, arm, True) if level == "up" else lower.evaluate(z, True)
        )[2]
        assert (term in terms) is present


def test_unknown_ablation_and_bad_parameter_are_rejected():
    with pytest.raises(ValueError, match="valid"):
        Ablation.without("no_such_part")
    with pytest.raises(ValueError, match="r_tube"):
        RefinementParams(r_tube=-1.0)
    with pytest.raises(ValueError, match="m_self"):
        RefinementParams(m_self=0.01)


def test_corridor_reference_ends_at_the_settled_terminal_on_the_corridors_yaw_branch():
    passage = e2_passage()
    corridor = passage.primary
    plain = CorridorReference.from_corridor(corridor, 0.0)
    settled = passage.basin.terminal_states[corridor.terminal].copy()
    settled[3] += 2 * np.pi  # the same heading on another branch
    ref = CorridorReference.from_corridor(corridor, 0.0, settled)
    np.testing.assert_allclose(ref.states[:-1], plain.states[:-1])
    np.testing.assert_allclose(ref.states[-1, :3], settled[:3])
    turn = ref.states[-1, 3] - plain.states[-1, 3]
    assert abs(turn) <= np.pi / 12 + 1e-9
    np.testing.assert_allclose(np.cos(ref.states[-1, 3]), np.cos(settled[3]), atol=1e-12)
