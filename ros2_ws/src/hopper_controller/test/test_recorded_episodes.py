"""The user's flow: record the running stack, reset it once, stop the recorder, learn from the bag.

sim_node (lockstep) + policy_node (pd_hop) run first; the recorder joins mid-stream, so its first
commands answer states it never saw; a ``/hopper/reset`` to x0^1 starts a second episode; the
recorder is stopped with SIGINT while the stack still runs. The training reader must take the bag:
leading/trailing unmatched messages dropped with a count, two episodes split at the reset, the
second one state for state the same closed loop run in this process (lockstep is exact).
"""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest
from conftest import StateProbe, cli_command, lockstep_sim, node_command

from hopper_common import topics
from hopper_common.state import X0_1
from hopper_common.testing import wait_until

pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]
pytest.importorskip("hopper_sim")
PERIOD_NS = 10_000_000


def in_process_rollout(steps: int) -> np.ndarray:
    from hopper_common.policies import PdHopPolicy
    from hopper_common.robot import SIM
    from hopper_sim.simulator import HopperSimulator, SimConfig

    policy = PdHopPolicy.for_robot(SIM)
    sim = HopperSimulator(SimConfig())  # sim_node's defaults
    try:
        states = [sim.reset(X0_1[:6])]
        for _ in range(steps):
            states.append(sim.step(np.clip(policy.output(states[-1]).u, -SIM.max_torque, SIM.max_torque)))
    finally:
        sim.close()
    return np.array(states)


def test_a_recording_of_the_running_stack_reads_as_episodes(rclpy_context, processes, tmp_path: Path) -> None:

    from hopper_common.rollout_bag import read_rollout_episodes
    from hopper_msgs.srv import ResetState

    controller = processes(node_command("policy_node", "-p", "policy_kind:=pd_hop"), "policy_node")
    sim = lockstep_sim(processes)
    probe = StateProbe("recorded_episodes_test")
    node, latest, reset, spin = probe.node, probe.stamps, probe.reset, probe.spin
    bag = tmp_path / "bag"
    try:
        wait_until(lambda: reset.service_is_ready() and node.count_publishers(topics.COMMAND) >= 1,
                   60.0, spin, "sim_node and policy_node")
        wait_until(lambda: len(latest) > 20, 30.0, spin, "the closed loop to run")
        recorder = processes(cli_command("record_cli", "-o", str(bag)), "recorder")  # mid-stream
        wait_until(lambda: all(f"matched {t}: 1 publisher" in recorder.output()
                               for t in (topics.STATE, topics.COMMAND, topics.POLICY_OUTPUT)),
                   60.0, spin, "the recorder")
        joined = latest[-1]
        wait_until(lambda: latest[-1] >= joined + 50 * PERIOD_NS, 60.0, spin, "0.5 s recorded before the reset")
        request = ResetState.Request()
        request.h, request.h_dot, request.phi_h, request.phi_h_dot, request.phi_k, request.phi_k_dot = X0_1[:6]
        future = reset.call_async(request)
        wait_until(future.done, 10.0, spin, "the reset")
        assert future.result().success, future.result().message
        st = future.result().state.header.stamp
        reset_stamp = st.sec * 1_000_000_000 + st.nanosec
        wait_until(lambda: latest[-1] >= reset_stamp + 100 * PERIOD_NS, 60.0, spin, "1 s after the reset")
        assert recorder.stop(signal.SIGINT) == 0, recorder.output()  # the stack keeps running
    finally:
        node.destroy_node()
    sim.stop(signal.SIGINT)
    controller.stop(signal.SIGINT)

    recording = read_rollout_episodes(bag)
    assert not recording.recovered, recording.warnings
    before, after = recording.episodes[-2:]  # the pd_hop policy answers from its first state
    assert after.stamps_ns[0] == reset_stamp and before.stamps_ns[-1] < reset_stamp
    assert after.num_steps >= 100 and before.num_steps >= 40
    for episode in recording.episodes:
        assert np.all(np.diff(episode.stamps_ns) == PERIOD_NS)
    np.testing.assert_allclose(after.states, in_process_rollout(after.num_steps), rtol=0, atol=1e-9)
    (summary,) = recording.warnings
    assert f"read {len(recording.episodes)} episode(s)" in summary and "split at 1 stamp jump(s)" in summary
    assert "dropped" in summary  # what the recorder caught of the stream's edges, counted

    distill_data = pytest.importorskip("hopper_learning.distill.data")  # the training reader takes it
    data = distill_data.dataset_from_bags([bag])
    assert data.num_rollouts == len(recording.episodes)
    assert len(data) == sum(e.num_steps for e in recording.episodes)
