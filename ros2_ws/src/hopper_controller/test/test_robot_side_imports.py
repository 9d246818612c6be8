"""The robot-side controller installs and runs without the offline stack (torch, PyBullet, learning code).

A fresh interpreter whose import system refuses torch, pybullet, hopper_learning, hopper_sim,
scikit-learn and matplotlib imports every hopper_controller module, answers states with the
bundled-format policies through the control core and records a bag with the recorder core.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from conftest import SRC_MSG_DIR

from hopper_common.bag.rollout import MSG_DIR_ENV

BLOCKED = ("torch", "pybullet", "pybullet_data", "hopper_learning", "hopper_sim", "sklearn", "matplotlib")

SCRIPT = textwrap.dedent(
    """
    import importlib.abc
    import sys

    BLOCKED = {blocked!r}


    class Refuse(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{{name}} is not installed on the robot")
            return None


    sys.meta_path.insert(0, Refuse())
    for name in list(sys.modules):
        if name.split(".")[0] in BLOCKED:
            del sys.modules[name]

    import importlib
    from pathlib import Path

    import numpy as np

    import hopper_controller
    modules = sorted(p.stem for p in Path(hopper_controller.__file__).parent.glob("*.py") if p.stem != "__init__")
    for module in modules:
        importlib.import_module("hopper_controller." + module)

    from hopper_common import topics
    from hopper_common.bag.rollout import HOPPER_STATE_TYPE, hopper_typestore
    from hopper_common.bag.read import read_bag
    from hopper_common.policy.pd_hop import PdHopPolicy
    from hopper_common.policy.tvlg import TvlgPolicy
    from hopper_common.robot import SIM
    from hopper_common.state import CONTROL_PERIOD_S, X0_1
    from hopper_controller.controller import PolicyController
    from hopper_controller.recorder import STACK_TOPICS, BagRecorder
    from hopper_controller.safety import Mode, SafetyConfig, SafetySupervisor

    T = 5
    tvlg = TvlgPolicy(np.full((T, 2), 0.1), np.zeros((T, 2, 7)), np.tile(X0_1, (T, 1)), np.zeros((T, 2, 2)))
    for policy in (PdHopPolicy.for_robot(SIM), tvlg):
        ctrl = PolicyController(policy, SafetySupervisor(SafetyConfig(SIM.max_torque, autostart=True)))
        for i in range(3):
            t = i * CONTROL_PERIOD_S
            step = ctrl.step(X0_1, 1_000_000_000 + int(t * 1e9), t)
            assert step.mode is Mode.RUNNING and np.all(np.isfinite(step.command)), step
    assert np.allclose(step.command, 0.1)

    store = hopper_typestore()
    State, Header, Time = (store.types[n] for n in (HOPPER_STATE_TYPE, "std_msgs/msg/Header",
                                                     "builtin_interfaces/msg/Time"))
    rec = BagRecorder(sys.argv[1])
    rec.declare(topics.STATE, STACK_TOPICS[topics.STATE])
    for i in range(3):
        msg = State(header=Header(stamp=Time(1, i), frame_id=""), h=float(i), h_dot=0.0, phi_h=0.0,
                    phi_h_dot=0.0, phi_k=0.0, phi_k_dot=0.0, contact=False, foot_force=0.0, robot_id="hopper")
        rec.write(topics.STATE, bytes(store.serialize_cdr(msg, HOPPER_STATE_TYPE)), 1_000 + i)
    rec.close()
    assert [m.message.h for m in read_bag(sys.argv[1]).messages] == [0.0, 1.0, 2.0]
    leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    assert not leaked, leaked
    print("imported", ", ".join(modules))
    """
).format(blocked=BLOCKED)


def test_controller_modules_import_and_run_without_torch_pybullet_or_learning_code(tmp_path):
    env = dict(os.environ)
    env.setdefault(MSG_DIR_ENV, str(SRC_MSG_DIR))
    result = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / "bag")], capture_output=True, text=True,
                            env=env, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    for module in ("policy_node", "controller", "recorder", "recorder_node", "policy_source", "safety"):
        assert module in result.stdout


def test_package_depends_on_no_offline_package():
    import xml.etree.ElementTree as ET
    from pathlib import Path

    root = ET.parse(Path(__file__).resolve().parents[1] / "package.xml").getroot()
    depends = {e.text for e in root if e.tag in ("depend", "exec_depend", "build_depend")}
    offline = {"hopper_learning", "hopper_sim", "python3-torch", "python3-pybullet-pip", "python3-matplotlib"}
    assert not depends & offline, sorted(depends & offline)
    assert {d for d in depends if d.startswith("hopper_")} == {"hopper_common", "hopper_msgs"}
