"""Per-call latency of one policy evaluation: numpy (what the controller runs) vs torch.

One state in, the action mean out, for the 7-10-10-10-23 feedback net and the 7-10-10-10-2 torque
net, all in one run on one thread: the numpy policy of hopper_common (``policy.output(x)``, which
also returns k, K, x_hat), torch eager and TorchScript (each including the numpy -> tensor -> numpy
conversion a controller would need). Prints p50/p99 in microseconds and ratios to numpy.

    OMP_NUM_THREADS=1 python benchmarks/bench_policy.py [--calls 20000]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
for pkg in ("hopper_common", "hopper_learning"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from hopper_common.policy.file import load_policy  # noqa: E402
from hopper_learning.distill.networks import FeedbackNet, TorqueNet, export_policy_file, export_torchscript  # noqa: E402


def _latencies(fn, states: np.ndarray, calls: int) -> np.ndarray:
    for x in states[:500]:  # warm-up (allocator, TorchScript profiling runs)
        fn(x)
    out = np.empty(calls)
    clock = time.perf_counter_ns
    for i in range(calls):
        x = states[i % len(states)]
        t0 = clock()
        fn(x)
        out[i] = clock() - t0
    return out / 1e3


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--calls", type=int, default=20000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    states = rng.normal(size=(1000, 7))
    states[:, 6] = rng.integers(0, 2, 1000)

    print(f"{'network':<14}{'implementation':<26}{'p50 [us]':>10}{'p99 [us]':>10}{'p50 / numpy':>13}")
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit's deprecation notice
        for cls in (FeedbackNet, TorqueNet):
            torch.manual_seed(0)
            net = cls()
            net.set_normalization(states)
            net.eval()
            policy = load_policy(export_policy_file(net, Path(tmp) / f"{cls.kind}.policy.safetensors"))
            scripted = torch.jit.load(str(export_torchscript(net, Path(tmp) / f"{cls.kind}.pt")))
            eager64 = net
            eager32 = cls(dtype=torch.float32)
            eager32.load_state_dict({k: v.float() for k, v in net.state_dict().items()})
            eager32.eval()

            def torch_call(module, dtype):
                def call(x):
                    with torch.inference_mode():
                        return module.action(torch.from_numpy(x).to(dtype).unsqueeze(0))[0].numpy()
                return call

            runs = {
                "numpy (policy.output)": lambda x: policy.output(x).u,
                "torch eager float64": torch_call(eager64, torch.float64),
                "torch eager float32": torch_call(eager32, torch.float32),
                "TorchScript float64": torch_call(scripted, torch.float64),
            }
            ref = np.array([runs["numpy (policy.output)"](x) for x in states[:100]])
            for name in ("torch eager float64", "TorchScript float64"):
                got = np.array([runs[name](x) for x in states[:100]])
                assert np.max(np.abs(got - ref)) < 1e-10, f"{name} disagrees with numpy"
            base = None
            for name, fn in runs.items():
                lat = _latencies(fn, states, args.calls)
                p50, p99 = np.percentile(lat, [50, 99])
                base = base or p50
                print(f"{cls.kind:<14}{name:<26}{p50:>10.1f}{p99:>10.1f}{p50 / base:>13.2f}")


if __name__ == "__main__":
    main()
