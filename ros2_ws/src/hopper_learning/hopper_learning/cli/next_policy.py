"""One iteration of the paper's loop offline: bags of a policy's runs in, the next policy out.

``next_policy --policy P.policy.safetensors --bags B1 B2 ... --out NEXT.policy.safetensors
[--prior-bags OLD1 ...] [--config optimize.yaml overlay] [--x0 1]``

The bags may come from anywhere (``ros2 bag record /hopper/state /hopper/command
/hopper/policy_output`` on the robot, ``learn_on_robot``, ``recorder_node``); each holds one run
of the policy ``P`` from x0. See :func:`hopper_learning.loop.on_robot.next_policy_from_bags`.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from hopper_learning.loop.optimize import load_config
from hopper_learning.pipeline.config import robot_optimize_config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="next_policy", description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", required=True, help="the tvlg policy file that produced the bags")
    parser.add_argument("--bags", nargs="+", required=True, help="one run of that policy per bag")
    parser.add_argument("--prior-bags", nargs="*", default=[], help="earlier iterations' bags for the GMM prior")
    parser.add_argument("--out", required=True, help="where to write the next tvlg policy file")
    parser.add_argument("--x0", type=int, choices=(1, 2), default=None, help="the runs' initial state (default: the policy's)")
    parser.add_argument("--robot", default=None, help="parameter set (default: the policy file's)")
    parser.add_argument("--config", help="YAML merged over the packaged optimize.yaml (default: the robot's)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from hopper_common.bag.read import BagError
    from hopper_common.policy.file import PolicyFileError, load_policy, make_provenance, read_policy_file, save_policy
    from hopper_common.policy.tvlg import TvlgPolicy
    from hopper_learning.loop.on_robot import next_policy_from_bags

    out = Path(args.out)
    if out.exists():
        print(f"next_policy: {out} exists (policies are never overwritten)", file=sys.stderr)
        return 2
    try:
        policy = load_policy(args.policy)
        loop = read_policy_file(args.policy).provenance.get("loop") or {}
    except (PolicyFileError, OSError) as err:
        print(f"next_policy: {err}", file=sys.stderr)
        return 2
    if not isinstance(policy, TvlgPolicy):
        print(f"next_policy: {args.policy} holds a {policy.kind} policy; the loop updates tvlg policies", file=sys.stderr)
        return 2
    if not isinstance(loop, dict):
        print(f"next_policy: {args.policy}: provenance 'loop' is not a mapping", file=sys.stderr)
        return 2
    policy.metadata.update({str(k): str(v) for k, v in loop.items()})  # the loop's state (horizon, eta, ...)
    robot = args.robot or policy.robot
    x0 = args.x0 if args.x0 is not None else int(policy.metadata.get("x0", "1"))
    try:
        config = load_config(args.config or robot_optimize_config(robot), {"run": {"x0": x0}, "simulator": {"robot": robot}})
        new, row = next_policy_from_bags(policy, args.bags, config, args.prior_bags)
    except (ValueError, FileNotFoundError, BagError) as err:
        print(f"next_policy: {err}", file=sys.stderr)
        return 2
    provenance = make_provenance(config.to_dict(), [*args.prior_bags, *args.bags], producer="hopper_learning.next_policy",
                                 result={k: row.get(k) for k in ("iteration", "horizon", "kl", "eta", "cost_samples",
                                                                 "phvs_samples", "message")},
                                 loop=dict(new.metadata))
    save_policy(out, new, provenance)
    print(f"next_policy: iteration {row['iteration']} from {len(args.bags)} runs of {row['horizon']} steps: "
          f"sample cost {row['cost_samples']:.3f}, KL {row.get('kl', float('nan')):.3g}, eta {row.get('eta', float('nan')):.3g}"
          f"{'; ' + row['message'] if row.get('message') else ''}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
