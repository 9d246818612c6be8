"""Distillation training speed: our ensemble step against the textbook torch loop, same run.

The pipeline trains each network as 4 seeded members x 20 000 Adam steps of 1024 samples
(config/train.yaml). This times, on one thread and interleaved in rounds so both see the same
machine load:

- ``ensemble``: :func:`hopper_learning.distill.training.train_net` with 4 members (the written-out
  backward pass over one flat parameter, fused Adam; ``distill/ensemble.py``), validation off;
- ``textbook``: the same 4 members trained the way torch's tutorials do it, each its own
  ``FeedbackNet``/``TorqueNet``, autograd and ``torch.optim.Adam``, one after the other (what
  each member's result is tested equal to, ``test_train.py``).

Data: the pipeline's size (16 800 training samples) drawn at random, or ``--dataset`` (a
``dataset.npz`` of ``distill_rollouts``). Prints the median ms per 4-member step over the rounds
and the ratio, and the arithmetic it stands for (forward + backward ~3x the forward's FLOP).

    python benchmarks/bench_training.py [--steps 400] [--rounds 5] [--dataset DIR/data/dataset.npz] [--hidden 10,10,10]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
for pkg in ("hopper_common", "hopper_learning", "hopper_sim"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from hopper_learning.distill.data import DistillDataset  # noqa: E402
from hopper_learning.distill.networks import FeedbackNet, TorqueNet, feedback_losses_of, torque_loss_of  # noqa: E402
from hopper_learning.distill.training import load_train_config, train_net  # noqa: E402

MEMBERS = 4


def _random_dataset(samples: int, rollouts: int = 280) -> DistillDataset:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(samples, 7))
    x[:, 6] = rng.integers(0, 2, samples)
    return DistillDataset(states=x, g=rng.normal(size=(samples, 2)), k=rng.normal(size=(samples, 2)),
                          K=rng.normal(size=(samples, 2, 7)), x_hat=rng.normal(size=(samples, 7)),
                          rollout=np.sort(rng.integers(0, rollouts, samples)),
                          sources=tuple(f"r{i}" for i in range(rollouts)))


def _textbook(kind: str, data: DistillDataset, config, steps: int) -> None:
    schedule = getattr(config, kind)
    as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
    x, g, k, K, x_hat = (as_t(a) for a in (data.states, data.g, data.k, data.K, data.x_hat))
    for seed in range(config.seed, config.seed + MEMBERS):
        torch.manual_seed(seed)
        net = (FeedbackNet if kind == "feedback_net" else TorqueNet)(config.network.hidden, config.network.activation,
                                                                     torch.float32)
        net.set_normalization(data.states)
        optimizer = torch.optim.Adam(net.parameters(), lr=schedule.learning_rate)
        sampler = torch.Generator().manual_seed(seed)
        for _ in range(steps):
            idx = torch.randint(len(data), (schedule.batch_size,), generator=sampler)
            if kind == "feedback_net":
                loss = feedback_losses_of(net(x[idx]), k[idx], K[idx], x_hat[idx], config.x_hat_loss,
                                          config.x_hat_anchor, net.input_std)["total"]
            else:
                loss = torque_loss_of(net(x[idx]), g[idx])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="Adam steps per timed run")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--dataset", type=Path, help="a dataset.npz (default: random data of the pipeline's size)")
    parser.add_argument("--hidden", help="hidden layer widths, e.g. 10,10,10 (the paper's; default: config/train.yaml's)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.dataset:
        from hopper_learning.distill.teacher_bags import load_dataset

        data = load_dataset(args.dataset)
    else:
        data = _random_dataset(16800)
    base = load_train_config()
    if args.hidden:
        base = replace(base, network=replace(base.network, hidden=tuple(int(w) for w in args.hidden.split(","))))
    config = replace(base, eval_every=10**9, torque_net=replace(base.torque_net, batches=args.steps, members=MEMBERS),
                     feedback_net=replace(base.feedback_net, batches=args.steps, members=MEMBERS))
    import hopper_learning.distill.training as training

    training.validate = lambda policies, *a, **k: [{"score": 0.0} for _ in policies]  # timing the loop only
    runs = {"ensemble": lambda kind: train_net(kind, data, None, config, progress=False),
            "textbook": lambda kind: _textbook(kind, data, config, args.steps)}
    for run in runs.values():  # warm-up: imports, allocator
        run("torque_net")
    print(f"{len(data)} samples, {MEMBERS} members x batch {base.feedback_net.batch_size}, {args.steps} steps x "
          f"{args.rounds} rounds, 1 thread")
    print(f"{'network':<14}{'ensemble [ms/step]':>20}{'textbook [ms/step]':>20}{'textbook / ensemble':>21}")
    hidden = list(config.network.hidden)
    for kind, outputs in (("feedback_net", 23), ("torque_net", 2)):
        times: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(args.rounds):
            for name, run in runs.items():
                t0 = time.perf_counter()
                run(kind)
                times[name].append(1e3 * (time.perf_counter() - t0) / args.steps)
        ours, textbook = (float(np.median(times[name])) for name in runs)
        sizes = [7, *hidden, outputs]
        flop = 3 * 2 * MEMBERS * base.feedback_net.batch_size * sum(a * b for a, b in zip(sizes, sizes[1:]))
        print(f"{kind:<14}{ours:>20.3f}{textbook:>20.3f}{textbook / ours:>20.2f}x   "
              f"({flop / 1e6:.1f} MFLOP per step: {flop / ours / 1e6:.2f} GFLOP/s)")


if __name__ == "__main__":
    main()
