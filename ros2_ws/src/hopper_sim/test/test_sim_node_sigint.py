"""sim_node stops on SIGINT whenever it comes during start-up.

A user's loop started ``ros2 run hopper_sim sim_node &`` from a script and sent SIGINT 2.5 s
later: a background job of a non-interactive shell inherits SIGINT *ignored*, so a SIGINT before
rclpy.init (1-2.5 s of imports under load) was discarded and the node ran on. Here each run starts
the installed executable with SIGINT ignored the same way and sends SIGINT after a seeded random
delay across the start-up; the node must be gone soon after. The delays are the stimulus, not a
wait for a peer. They start at 0.5 s: until the interpreter has loaded the entry point (0.1-0.4 s
measured at load 8.5) no code of ours runs, and an ignored SIGINT is the kernel's to discard.
On the old code this fails in one of the first runs (still running, or an RCLError traceback when
rclpy's handler shut the context down under the node's constructor).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip("hopper_msgs")
from ament_index_python.packages import get_package_prefix  # noqa: E402

RUNS = 10
# Start-up ends when the node is spinning; a hang never ends, so the bound only has to cover a
# loaded machine's start-up (the original report checked 3 s after the SIGINT on an idle one).
GONE_WITHIN_S = 20.0


def sim_node_executable() -> str:
    return os.path.join(get_package_prefix("hopper_sim"), "lib", "hopper_sim", "sim_node")


def test_sigint_during_start_up_stops_sim_node_every_time():
    rng = np.random.default_rng(7)
    env = dict(os.environ)  # loopback-only on the test process's claimed domain (hopper_common.testing)
    for run, delay in enumerate(rng.uniform(0.5, 2.5, size=RUNS)):
        process = subprocess.Popen(
            [sim_node_executable()], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # as `cmd &` in a script
        )
        try:
            time.sleep(delay)
            process.send_signal(signal.SIGINT)
            started = time.monotonic()
            try:
                _, err = process.communicate(timeout=GONE_WITHIN_S)
            except subprocess.TimeoutExpired:
                pytest.fail(f"run {run}: sim_node still running {GONE_WITHIN_S} s after a SIGINT sent "
                            f"{delay:.2f} s after its start")
            assert process.returncode == 0, f"run {run} (SIGINT at {delay:.2f} s): exit {process.returncode}\n{err[-2000:]}"
            assert "Traceback" not in err, err[-2000:]
            assert time.monotonic() - started < GONE_WITHIN_S
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
