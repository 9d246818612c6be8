"""sim_node (lockstep) + policy_node + recorder as three processes: the policy makes the hopper hop.

The main job in miniature: reset to x0^1 once everything is connected, run, record, cut the
episode out of the bag. Lockstep makes the run exactly reproducible, so the recorded trajectory
must equal the same policy closed around the simulator in this process, state for state.

Why the PHVS threshold: with zero torque the hopper dropped from x0^1 lands and stays down, PHVS
stays near 0 (measured below as the baseline); a hop that clears 0.15 m leaves the ground at
about sqrt(2 g 0.05) ~ 1 m/s, which over ~10 stance pushes a second gives PHVS of order 0.1-0.5.
0.1 (and 20x the baseline) separates hopping from not hopping with a wide margin either way.
"""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest
from conftest import StateProbe, cli_command, lockstep_sim, node_command

from hopper_common import topics
from hopper_common.state import CONTROL_PERIOD_S, X0_1
from hopper_common.testing import wait_until

pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]
hopper_sim = pytest.importorskip("hopper_sim")
metrics = pytest.importorskip("hopper_common.metrics")

SECONDS = 3.0
PHVS_THRESHOLD = 0.1


def in_process_rollout(policy, steps: int, max_torque: float) -> np.ndarray:
    from hopper_sim.simulator import HopperSimulator, SimConfig

    sim = HopperSimulator(SimConfig())  # sim_node's defaults
    try:
        states = [sim.reset(X0_1[:6])]
        for _ in range(steps):
            u = np.zeros(2) if policy is None else np.clip(policy.output(states[-1]).u, -max_torque, max_torque)
            states.append(sim.step(u))
    finally:
        sim.close()
    return np.array(states)


def bundled_policy():
    from hopper_controller.policy_source import PolicySourceError, default_policy_path

    try:
        path = default_policy_path()
    except PolicySourceError:
        return None
    return path if path.is_file() else None


@pytest.mark.parametrize("kind", ["pd_hop", "feedback_net"])
def test_the_policy_hops_in_the_lockstep_simulator(rclpy_context, processes, tmp_path: Path, kind):

    from hopper_common.policies import PdHopPolicy
    from hopper_common.policy_file import load_policy
    from hopper_common.robot import SIM
    from hopper_controller.episode import episode_from_bag
    from hopper_msgs.srv import ResetState

    if kind == "pd_hop":
        policy, name = PdHopPolicy.for_robot(SIM), "pd_hop:built-in"
    else:  # the node's default: the bundled feedback policy
        path = bundled_policy()
        if path is None:
            pytest.skip("the bundled feedback policy (hopper_learning's) is not installed yet")
        policy, name = load_policy(path), f"feedback_net:{path.name}"
    bag = tmp_path / "bag"
    recorder = processes(cli_command("record_cli", "-o", str(bag)), "recorder")
    controller = processes(node_command("policy_node", "-p", f"policy_kind:={kind}"), "policy_node")
    sim = lockstep_sim(processes)
    probe = StateProbe("closed_loop_test")
    node, latest, reset, spin = probe.node, probe.stamps, probe.reset, probe.spin
    try:
        # Everyone listens to everyone before the episode starts.
        wait_until(lambda: reset.service_is_ready() and node.count_subscribers(topics.STATE) >= 3
                   and node.count_publishers(topics.COMMAND) >= 1 and node.count_subscribers(topics.COMMAND) >= 2
                   and all(f"matched {t}: 1 publisher" in recorder.output()
                           for t in (topics.STATE, topics.COMMAND, topics.POLICY_OUTPUT)),
                   60.0, spin, "sim_node, policy_node and the recorder")
        wait_until(lambda: len(latest) > 20, 30.0, spin, "the closed loop to run")  # answers flow both ways
        request = ResetState.Request()
        request.h, request.h_dot, request.phi_h, request.phi_h_dot, request.phi_k, request.phi_k_dot = X0_1[:6]
        future = reset.call_async(request)
        wait_until(future.done, 10.0, spin, "the reset")
        assert future.result().success, future.result().message
        st = future.result().state.header.stamp
        start = st.sec * 1_000_000_000 + st.nanosec
        steps = int(round(SECONDS / CONTROL_PERIOD_S))
        wait_until(lambda: latest and latest[-1] >= start + (steps + 5) * 10_000_000, 60.0, spin,
                   f"{SECONDS} s of simulated time")
    finally:
        node.destroy_node()
    sim.stop(signal.SIGINT)
    controller.stop(signal.SIGINT)
    assert recorder.stop(signal.SIGINT) == 0, recorder.output()

    episode = episode_from_bag(bag, start_stamp_ns=start, duration_s=SECONDS)
    assert episode.num_steps == steps, episode.warnings  # every state answered in time
    assert episode.policy == name
    # Lockstep over DDS is the same closed loop as in one process: no step was lost, delayed or
    # answered with a substitute torque (the simulator's start-up timeouts precede the reset).
    reference = in_process_rollout(policy, steps, SIM.max_torque)
    np.testing.assert_allclose(episode.states, reference, rtol=0, atol=1e-9)
    phvs = metrics.phvs(episode.states)
    hops = metrics.hop_count(episode.states)
    baseline = metrics.phvs(in_process_rollout(None, steps, SIM.max_torque))
    assert phvs > PHVS_THRESHOLD and phvs > 20 * baseline, (phvs, baseline)
    assert hops >= 5, hops  # continuous hopping, not one bounce
