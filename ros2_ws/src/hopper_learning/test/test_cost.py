import numpy as np

from hopper_common.robot import SIM
from hopper_common.state import CONTACT, PHI_H, PHI_K, X0_1, foot_height
from hopper_learning.traj_opt.cost import HopperJumpCost


def test_cost_values_match_paper_terms():
    cost = HopperJumpCost()
    air = X0_1.copy()  # foot 0.119 m above the floor
    ground = X0_1.copy()
    ground[CONTACT] = 1.0
    u = np.array([0.5, -1.0])
    assert np.isclose(cost.cost(air, u), 0.001 * 1.25)  # at the landing posture
    assert np.isclose(cost.cost(ground, u), 0.2 * 1.3**2 + 0.2 * 2.3**2 + 0.001 * 1.25)


def test_jump_mode_from_contact_or_foot_clearance():
    cost = HopperJumpCost(foot_clearance=0.005)
    x = X0_1.copy()
    assert not cost.jump_mode(x)
    x[0] -= foot_height(x, SIM) - 0.003  # foot 3 mm above the floor, no contact flag yet
    assert cost.jump_mode(x)
    states = np.tile(X0_1, (5, 4, 1))
    states[:3, 2, CONTACT] = 1.0
    assert cost.nominal_modes(states).tolist() == [False, False, True, False]


def test_a_tied_mode_vote_keeps_the_previous_mode_instead_of_jumping():
    cost = HopperJumpCost()
    states = np.tile(X0_1, (4, 5, 1))
    states[:2, 1:4, CONTACT] = 1.0  # steps 1-3: two of four samples in contact, a tie
    states[:3, 3, CONTACT] = 1.0  # step 3: three of four, a majority for jump
    assert cost.nominal_modes(states).tolist() == [False, False, False, True, False]
    states[:, 0, CONTACT] = 1.0  # in contact from the start: the ties after it stay jump
    assert cost.nominal_modes(states).tolist() == [True, True, True, True, False]
    states[:2, 0, CONTACT] = 0.0  # a tie at the first step: the mean state's foot is in the air
    assert cost.nominal_modes(states).tolist() == [False, False, False, True, False]


def test_expansion_matches_finite_differences_and_marks_switches():
    rng = np.random.default_rng(0)
    cost = HopperJumpCost()
    T = 6
    x = np.tile(X0_1, (T, 1)) + 0.1 * rng.normal(size=(T, 7))
    x[:, CONTACT] = [0, 0, 1, 1, 0, 0]
    u = rng.normal(size=(T, 2))
    e = cost.expand(x, u)
    assert e.jump.tolist() == [False, False, True, True, False, False]
    assert e.switch_after.tolist() == [False, True, False, True, False, False]
    h = 1e-6
    for t in range(T):
        for i in range(7):
            d = np.zeros(7)
            d[i] = h
            fd = (cost.cost(x[t] + d, u[t], e.jump[t]) - cost.cost(x[t] - d, u[t], e.jump[t])) / (2 * h)
            assert np.isclose(e.lx[t, i], fd, atol=1e-6)
        for j in range(2):
            d = np.zeros(2)
            d[j] = h
            fd = (cost.cost(x[t], u[t] + d, e.jump[t]) - cost.cost(x[t], u[t] - d, e.jump[t])) / (2 * h)
            assert np.isclose(e.lu[t, j], fd, atol=1e-6)
    assert np.allclose(e.lxx[:, PHI_H, PHI_H], 0.4) and np.allclose(e.lxx[:, PHI_K, PHI_K], 0.4)
    assert np.allclose(e.luu, 0.002 * np.eye(2))


def test_the_joint_limit_term_grows_past_the_margin_and_its_expansion_is_exact():
    """The optional joint-limit term (not the paper's): zero inside the limits less the margin, quadratic
    beyond, with derivatives that match finite differences on both sides; weight 0 is the paper's cost."""
    from hopper_common.robot import HIP_LIMITS, KNEE_LIMITS

    paper, limited = HopperJumpCost(), HopperJumpCost(joint_limit_weight=5.0, joint_limit_margin=0.1)
    T = 4
    x = np.tile(X0_1, (T, 1))
    x[:, PHI_H] = [0.5, HIP_LIMITS[0] + 0.05, HIP_LIMITS[1] - 0.02, 1.0]  # inside, in the lower margin, the upper
    x[:, PHI_K] = [1.0, 1.0, KNEE_LIMITS[0] - 0.1, KNEE_LIMITS[1] + 0.1]  # inside, inside, past the lower, the upper
    u = np.zeros((T, 2))
    extra = limited.cost(x, u) - paper.cost(x, u)
    expected = 5.0 * np.array([0.0, 0.05**2, 0.08**2 + 0.2**2, 0.2**2])
    np.testing.assert_allclose(extra, expected, atol=1e-12)
    e = limited.expand(x, u)
    h = 1e-7
    for t in range(T):
        for i in (PHI_H, PHI_K):
            d = np.zeros(7)
            d[i] = h
            fd = (limited.cost(x[t] + d, u[t], e.jump[t]) - limited.cost(x[t] - d, u[t], e.jump[t])) / (2 * h)
            assert np.isclose(e.lx[t, i], fd, atol=1e-5)
    assert e.lxx[0, PHI_H, PHI_H] == 0.4 and e.lxx[1, PHI_H, PHI_H] == 0.4 + 10.0 and e.lxx[3, PHI_K, PHI_K] == 0.4 + 10.0
    same = paper.expand(x, u)
    for name in ("l", "lx", "lxx"):  # weight 0: the paper's terms, bit for bit
        np.testing.assert_array_equal(getattr(HopperJumpCost(joint_limit_weight=0.0).expand(x, u), name), getattr(same, name))


def test_the_knee_clearance_term_starts_below_its_height_and_its_gradient_is_exact():
    """The optional knee-clearance term (not the paper's): zero while the knee is above the clearance,
    w (c - z_knee)^2 below it, its gradient that of finite differences in h and phi_h; weight 0 is the paper's."""
    paper, guarded = HopperJumpCost(), HopperJumpCost(knee_clearance_weight=1000.0, knee_clearance=0.025)
    T = 3
    x = np.tile(X0_1, (T, 1))
    x[:, PHI_H] = 1.2
    l1 = paper.robot.thigh_length
    x[:, 0] = l1 * np.cos(1.2) + np.array([0.05, 0.02, 0.005])  # knee 50 mm, 20 mm, 5 mm above the floor
    u = np.zeros((T, 2))
    np.testing.assert_allclose(guarded.cost(x, u) - paper.cost(x, u), 1000.0 * np.array([0.0, 0.005**2, 0.02**2]),
                               atol=1e-12)
    e = guarded.expand(x, u)
    step = 1e-7
    for t in range(T):
        for i in (0, PHI_H):
            d = np.zeros(7)
            d[i] = step
            fd = (guarded.cost(x[t] + d, u[t], e.jump[t]) - guarded.cost(x[t] - d, u[t], e.jump[t])) / (2 * step)
            assert np.isclose(e.lx[t, i], fd, rtol=1e-5, atol=1e-7)
    assert e.lxx[0, 0, 0] == 0.0 and e.lxx[2, 0, 0] == 2000.0  # curvature only where the term is active
    for name in ("l", "lx", "lxx"):
        np.testing.assert_array_equal(getattr(HopperJumpCost(knee_clearance_weight=0.0).expand(x, u), name),
                                      getattr(paper.expand(x, u), name))
