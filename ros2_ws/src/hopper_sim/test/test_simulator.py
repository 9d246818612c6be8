"""Physics checks of the simulation core: what the learning, driver and controller code relies on."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pybullet as pb
import pytest

from hopper_common.robot import REAL, SIM
from hopper_common.state import CONTACT, H_DOT, PHI_H, PHI_K, PHI_K_DOT, X0_1, X0_2, H, foot_height
from hopper_sim.geometry import leg_points
from hopper_sim.model import SHANK_LINK
from hopper_sim.scripted import ScriptedHop, run_scripted_hop
from hopper_sim.simulator import GRAVITY, HopperSimulator, SimConfig


@pytest.fixture(scope="module")
def sim():
    with HopperSimulator() as s:
        yield s


@pytest.fixture(scope="module")
def hop():
    with HopperSimulator() as s:
        states, actions = run_scripted_hop(s, 1.5)
    return states, actions


def mechanical_energy(sim: HopperSimulator, x: np.ndarray) -> float:
    r = sim.robot
    q_dot = x[[H_DOT, 3, PHI_K_DOT]]
    kinetic = 0.5 * q_dot @ sim.mass_matrix() @ q_dot
    _, knee, _ = leg_points(x, r)
    thigh_com = x[H] - 0.5 * r.thigh_length * math.cos(x[PHI_H])
    shank_com = knee[1] - 0.5 * r.shank_length * math.cos(x[PHI_H] - x[PHI_K])
    potential = GRAVITY * (r.hip_mass * x[H] + r.thigh_mass * thigh_com + r.shank_mass * shank_com)
    return float(kinetic + potential)


@pytest.mark.parametrize("name, params", [("sim", SIM), ("real", REAL)])
def test_both_parameter_sets_load_with_their_masses(name, params):
    with HopperSimulator(SimConfig(robot=name)) as s:
        masses = [pb.getDynamicsInfo(s._body, i, physicsClientId=s._client)[0] for i in range(3)]
        assert masses == pytest.approx([params.hip_mass, params.thigh_mass, params.shank_mass])
        assert s.mass_matrix()[0, 0] == pytest.approx(params.total_mass)
        assert s.config.contact_threshold == params.contact_force_threshold


def test_reset_follows_the_angle_convention_of_hopper_common(sim):
    for x0 in (X0_1, X0_2):
        x = sim.reset(x0)
        assert np.array_equal(x[:6], x0[:6]) and x[CONTACT] == 0.0
        foot = pb.getLinkState(sim._body, SHANK_LINK, physicsClientId=sim._client)[0]
        # The shank's centre of mass is half-way down the shank.
        knee = leg_points(x, sim.robot)[1]
        expected = 0.5 * (knee + leg_points(x, sim.robot)[2])
        assert (foot[0], foot[2]) == pytest.approx(tuple(expected), abs=1e-9)
    assert foot_height(sim.reset(X0_1), SIM) == pytest.approx(0.1192, abs=1e-4)  # in the air
    assert np.array_equal(sim.reset(X0_1[:6]), sim.reset())


def test_substeps_per_step_splits_a_control_step_bit_for_bit():
    """The driver's emulated board steps the physics one substep per board cycle."""
    u = [0.2, 0.2]
    with HopperSimulator(SimConfig(robot="real", substep_s=0.001)) as whole:
        whole.reset(X0_2)
        x_whole = [whole.step(u) for _ in range(30)]
    with HopperSimulator(SimConfig(robot="real", substep_s=0.001, substeps_per_step=1)) as split:
        split.reset(X0_2)
        x_split = []
        for _ in range(30):
            for _ in range(10):
                x = split.step(u)
            x_split.append(x)
        assert split.step_count == 300 and split.time == pytest.approx(0.3)
        assert split.config.step_s == 0.001
    assert any(x[CONTACT] for x in x_whole)  # through a touch-down
    for a, b in zip(x_whole, x_split):
        assert np.array_equal(a, b)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="substeps_per_step"):
            SimConfig(substeps_per_step=bad)


def test_free_fall_matches_gravity():
    with HopperSimulator() as s:
        s.set_terrain(-10.0)
        s.reset(X0_1)
        for _ in range(50):
            x = s.step([0.0, 0.0])
        t = s.time
        assert t == pytest.approx(0.5)
        assert x[H_DOT] == pytest.approx(-GRAVITY * t, rel=1e-9)
        # Semi-implicit Euler is off by g dt t / 2 = 1.2 mm here.
        assert x[H] == pytest.approx(X0_1[H] - 0.5 * GRAVITY * t**2, abs=2e-3)
        assert x[PHI_H] == pytest.approx(X0_1[PHI_H], abs=1e-9) and x[PHI_K] == pytest.approx(X0_1[PHI_K], abs=1e-9)


def test_zero_torque_never_gains_energy():
    with HopperSimulator() as s:
        s.set_terrain(-10.0)
        s.reset([0.3, 1.0, 1.0, 20.0, 1.5, -40.0])
        energies = [mechanical_energy(s, s.state)]
        for _ in range(40):
            energies.append(mechanical_energy(s, s.step([0.0, 0.0])))
        assert np.all(np.diff(energies) <= 1e-9)
        assert energies[-1] < energies[0] - 0.01  # damping dissipates the joint motion
        # Including the impact and the collapse on the floor.
        s.set_terrain(0.0)
        x = s.reset(X0_1)
        e0 = mechanical_energy(s, x)
        for _ in range(150):
            x = s.step([0.0, 0.0])
            assert mechanical_energy(s, x) <= e0 + 1e-6


def test_foot_penetration_at_rest_is_small_and_the_flag_set(sim):
    # Stand with the foot under the hip (knee = 2 hip), base at 0.153 m: above the 0.1 m fall line.
    policy = ScriptedHop(sim.robot, crouch=(0.7, 1.4), settle_s=10.0)
    x = sim.reset([0.16, 0, 0.7, 0, 1.4, 0])
    for _ in range(100):
        x = sim.step(policy(x, 0.01))
    assert x[CONTACT] == 1.0 and sim.failure is None
    assert x[H] == pytest.approx(0.2 * math.cos(0.7), abs=0.01)
    penetration = -sim.closest_ground_distance(SHANK_LINK)
    assert 0.0 <= penetration < 1e-4
    assert sim.foot_force == pytest.approx(SIM.total_mass * GRAVITY, rel=0.02)
    assert abs(x[H_DOT]) < 1e-3


def test_zero_torque_drop_lands_with_contact_then_collapses(sim):
    x = sim.reset(X0_1)
    contact = []
    for _ in range(100):
        x = sim.step([0.0, 0.0])
        contact.append(x[CONTACT])
    first = contact.index(1.0)
    assert 0.1 < first * 0.01 < 0.2  # the foot starts 0.119 m up
    assert sim.failure is not None  # without torque the leg folds until the base hits the floor
    assert x[H] < 0.1 and abs(x[H_DOT]) < 1e-2


def test_torque_limits_hold_and_are_reported(sim):
    sim.reset(X0_1)
    sim.step([5.0, -7.0])
    assert np.array_equal(sim.applied_torque, [SIM.max_torque, -SIM.max_torque])
    assert sim.torque_clamped.tolist() == [True, True]
    sim.step([0.5, -1.3])
    assert np.array_equal(sim.applied_torque, [0.5, -1.3])
    assert sim.torque_clamped.tolist() == [False, False]
    with pytest.raises(ValueError, match="finite"):
        sim.step([math.nan, 0.0])
    with pytest.raises(ValueError, match="2 entries"):
        sim.step([0.0])
    with pytest.raises(ValueError, match="6 or 7"):
        sim.reset([0.0, 1.0])


def test_scripted_hop_leaves_the_ground_and_lands_again(hop):
    states, _ = hop
    c = states[:, CONTACT]
    takeoff = np.flatnonzero((c[:-1] == 1.0) & (c[1:] == 0.0))
    assert takeoff.size >= 1
    landing = np.flatnonzero((c[:-1] == 0.0) & (c[1:] == 1.0))
    assert np.any(landing > takeoff[0])
    flight = states[takeoff[0] + 1 : landing[landing > takeoff[0]][0] + 1]
    assert foot_height(flight, SIM).max() > 0.05
    assert states[:, H_DOT].max() > 1.2
    assert states[takeoff[0]:, H].max() > 0.2


def test_reset_then_step_is_a_pure_function_of_state_and_action(hop):
    states, actions = hop
    with HopperSimulator() as busy, HopperSimulator() as fresh:
        busy.reset(X0_2)
        for k in (10, 50, 62, 70, 100):  # in the air, standing, pushing, flying, landed
            for _ in range(5):
                busy.step([0.4, -0.9])  # a history that must not leak
            busy.reset(states[k])
            fresh.reset(states[k])
            a, b = busy.step(actions[k]), fresh.step(actions[k])
            assert np.array_equal(a, b)
            assert a == pytest.approx(states[k + 1], abs=1e-6)


DETERMINISM_SCRIPT = """
import hashlib, numpy as np
from hopper_sim.simulator import HopperSimulator, SimConfig
from hopper_sim.scripted import run_scripted_hop
with HopperSimulator(SimConfig(seed=7, action_noise=0.05)) as s:
    states, actions = run_scripted_hop(s, 1.0)
print(hashlib.sha256(states.tobytes()).hexdigest())
"""


def test_same_seed_gives_bit_identical_states_across_processes():
    import hashlib

    with HopperSimulator(SimConfig(seed=7, action_noise=0.05)) as s:
        states, _ = run_scripted_hop(s, 1.0)
    here = hashlib.sha256(states.tobytes()).hexdigest()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    out = subprocess.run([sys.executable, "-c", DETERMINISM_SCRIPT], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == here
    with HopperSimulator(SimConfig(seed=8, action_noise=0.05)) as s:
        other, _ = run_scripted_hop(s, 1.0)
    assert not np.array_equal(other, states)


def test_action_noise_has_the_configured_variance():
    beta = 0.04
    with HopperSimulator(SimConfig(seed=1, action_noise=beta)) as s:
        s.set_terrain(-100.0)
        s.reset([2.5, 0, 1.3, 0, 2.3, 0])  # high on the rail (resets are held to it); torques only
        noise = np.array([s.step([0.1, -0.2]) is not None and s.applied_torque - [0.1, -0.2] for _ in range(1000)])
    assert noise.mean(axis=0) == pytest.approx([0.0, 0.0], abs=0.03)
    assert noise.var(axis=0) == pytest.approx([beta, beta], rel=0.15)


def test_floor_height_change_takes_effect_mid_flight():
    with HopperSimulator() as s:
        s.reset(X0_1)
        s.step([0.0, 0.0])
        s.set_terrain(-0.05)  # lowered in flight: touch-down comes later and lower
        assert s.terrain.floor_height == -0.05
        x = s.state
        while x[CONTACT] == 0.0 and s.time < 1.0:
            x = s.step([0.0, 0.0])
        assert foot_height(x, SIM) == pytest.approx(-0.05 + s.config.geometry.foot_radius, abs=3e-3)
        assert s.time >= 0.18  # 0.164 m of free fall instead of 0.114 m


def test_slope_tilts_the_floor_under_the_rail():
    slope = math.radians(20.0)
    with HopperSimulator() as s:
        s.set_terrain(0.0, slope)
        x = s.reset(X0_1)
        while x[CONTACT] == 0.0 and s.time < 1.0:
            x = s.step([0.0, 0.0])
        foot = leg_points(x, SIM)[2]
        assert s.terrain.signed_distance(foot[0], foot[1]) == pytest.approx(s.config.geometry.foot_radius, abs=3e-3)
        # On a flat floor the same foot position would still be in the air.
        assert foot[1] - s.config.geometry.foot_radius > 1e-3 or foot[0] < 0
        normal = pb.getContactPoints(s._body, s._ground, SHANK_LINK, physicsClientId=s._client)[0][7]
        assert normal == pytest.approx((-math.sin(slope), 0.0, math.cos(slope)), abs=1e-6)


def test_failures_are_detected_and_latched():
    with HopperSimulator() as s:
        s.reset([0.09, 0, math.pi, 0, 0.0, 0])  # leg pointing up, base low
        assert s.failure == "fall"
        s.set_terrain(0.0, 0.7)  # the floor rises on the knee's side, the foot is still above it
        s.reset([0.115, 0, 1.3, 0, 2.3, 0])
        assert s.failure == "knee_ground_contact"
        s.set_terrain(0.0, 0.0)
        s.reset([0.015, 0, math.pi, 0, 0.0, 0])
        assert s.failure == "hip_ground_contact"
        s.reset(X0_1)
        assert s.failure is None
        s.reset([0.12, 0, math.pi, 0, 0.0, 0])
        assert s.failure is None
        for _ in range(20):
            s.step([0.0, 0.0])
        assert s.failure == "hip_ground_contact" or s.failure == "fall"
        s.set_terrain(-1.0)
        s.step([0.0, 0.0])
        assert s.failure is not None  # latched until reset
    with pytest.raises(ValueError, match="slope"):
        s.set_terrain(0.0, 2.0)


def apex_of_hop(substep: float, damping: str = "mixed") -> float:
    with HopperSimulator(SimConfig(substep_s=substep, damping=damping)) as s:
        states, _ = run_scripted_hop(s, 1.1)
    return float(states[60:, H].max())


def test_damping_is_converged_at_the_default_substep():
    reference = apex_of_hop(0.0001)
    default = apex_of_hop(SimConfig().substep_s)
    assert abs(default - reference) < 1e-3
    assert abs(apex_of_hop(0.001) - reference) < 3e-3


def test_explicit_damping_explodes_at_1ms_where_the_mixed_scheme_is_stable():
    # Straight horizontal leg: the configuration with the largest damping rate of M^-1 D.
    spinning = [0.5, 0.0, 1.6, 0.0, 0.0, 0.5]
    rates = {}
    for damping in ("explicit", "mixed"):
        with HopperSimulator(SimConfig(substep_s=0.001, damping=damping)) as s:
            s.set_terrain(-10.0)
            s.reset(spinning)
            for _ in range(5):
                x = s.step([0.0, 0.0])
            rates[damping] = abs(x[PHI_K_DOT])
    assert rates["mixed"] < 0.5
    assert not rates["explicit"] < 1e3
    # The free knee relaxes with the damping time constant: a converged scheme agrees at 0.1 ms.
    with HopperSimulator(SimConfig(substep_s=0.0001)) as fine, HopperSimulator() as default:
        for s in (fine, default):
            s.set_terrain(-10.0)
            s.reset(spinning)
        for _ in range(10):
            a, b = fine.step([0.3, -0.3]), default.step([0.3, -0.3])
            assert a[[PHI_H, PHI_K]] == pytest.approx(b[[PHI_H, PHI_K]], abs=2e-3)


def test_the_configured_friction_is_the_one_simulated():
    """A lateralFriction passed with maxJointVelocity is dropped by PyBullet: the leg kept Bullet's 0.5."""
    from hopper_sim.simulator import ALL_JOINTS

    def push_off(friction: float) -> np.ndarray:
        sim = HopperSimulator(SimConfig(friction=friction))
        assert [pb.getDynamicsInfo(sim._body, j, physicsClientId=sim._client)[1] for j in ALL_JOINTS] == [friction] * 3
        sim.reset(X0_1)
        return np.array([sim.step([0.5, -1.2]) for _ in range(40)])

    assert np.array_equal(push_off(0.5), push_off(SimConfig().friction))
    assert not np.allclose(push_off(0.05), push_off(2.0))  # the foot slides on ice, not on rubber


def test_the_torque_scale_scales_what_the_joints_get_not_what_the_host_commanded():
    """The motors' torque-constant error: a command u on a robot of scale s moves it as s u does on
    scale 1, bit for bit, and the limit clamps the command before the error (as the board's current limit)."""
    def run(scale: float, torques: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
        with HopperSimulator(SimConfig(robot=REAL, torque_scale=scale)) as s:
            s.reset(X0_1)
            states = np.array([s.step(u) for u in torques])
            return states, s.applied_torque.copy()

    commands = [[0.3, -0.4 + 0.01 * t] for t in range(30)]
    scaled, reported = run(1.1, commands)
    assert np.array_equal(reported, commands[-1])
    assert np.array_equal(scaled, run(1.0, [[u * 1.1 for u in c] for c in commands])[0])
    assert not np.allclose(scaled, run(1.0, commands)[0])
    over = [[5.0, -5.0]] * 5  # clamped at the limit first, then scaled
    limit = REAL.max_torque
    assert np.array_equal(run(0.9, over)[0], run(1.0, [[limit * 0.9, -limit * 0.9]] * 5)[0])


def test_invalid_config_is_named():
    with pytest.raises(ValueError, match="torque_scale"):
        SimConfig(torque_scale=0.0)
    with pytest.raises(ValueError, match="substep_s"):
        SimConfig(substep_s=0.003)
    with pytest.raises(ValueError, match="unknown robot parameter set"):
        SimConfig(robot="moon")
    with pytest.raises(ValueError, match="friction"):
        SimConfig(friction=-1.0)
