"""Each pipeline run's two iLQR teachers, noise-free from their x0 over their optimised horizon, on the
`real` physics at each true damping: PHVS, F where the knee or hip touched the floor (the table's rule).

    python reports/ablations/robust-teachers/teachers_across.py RUN...   (after source scripts/env.sh)

Each line: the run folder's name, per start the optimised horizon and the cells at 0.005, 0.01, 0.02, 0.03, 0.05.
"""
import math
import sys
from dataclasses import replace

from hopper_common.metrics import phvs
from hopper_common.robot import robot_parameters
from hopper_common.state import initial_state
from hopper_learning.config import package_config_path
from hopper_learning.loop.sample_sources import run_policy
from hopper_learning.simulator import make_simulator
from hopper_learning.tvlg import load_npz

nominal = robot_parameters(str(package_config_path("robot_real_midpoint.yaml")))
D = (0.005, 0.01, 0.02, 0.03, 0.05)
sims = {d: make_simulator(robot=replace(nominal, joint_damping=(d, d)), fall_height=-math.inf) for d in D}
for run in sys.argv[1:]:
    cells = []
    for x in (1, 2):
        pol = load_npz(f"{run}/ilqr_x0{x}/policy.npz")
        T = int(pol.metadata.get("horizon", pol.horizon))  # past it the policy is the initial PD hold
        for d in D:
            r = run_policy(sims[d], pol, initial_state(x), T, None, mean_limit=None)
            cells.append(f"{T}:" * (d == D[0]) + f"{phvs(r.states):.2f}{'F' if r.failure else ''}")
    print(f"{run.split('/')[-1]:12s} x01: {' '.join(cells[:5])} | x02: {' '.join(cells[5:])}")
