"""Distillation training speed: the fused (compiled) step against the eager reference, same run.

The pipeline trains each network as 4 seeded members x 20 000 Adam steps of 1024 samples
(config/train.yaml). This times :func:`hopper_learning.distill.training.train_net` with 4 members,
validation off, on one thread, interleaved in rounds so every implementation sees the same load:

- ``fused``: ``step: fused``, the default (``distill/fused_step.py``: the step compiled by
  torch.compile into one graph). Its compile happens before the rounds and is printed apart: the
  first call of this process (from inductor's on-disk cache when warm; ``--cold`` empties it first);
- ``eager``: ``step: eager``, the reference (``distill/ensemble.py``'s written-out backward pass,
  torch's fused Adam, op by op);
- ``textbook`` (``--textbook``): the same 4 members trained the way torch's tutorials do it, each
  its own net, autograd and ``torch.optim.Adam``, one after the other.

Data: the pipeline's size (16 800 training samples) drawn at random, or ``--dataset`` (a
``dataset.npz`` of ``distill_rollouts``). Prints, per network, the median ms per 4-member step
over the rounds, the training loop's steady state: a run of 2 N steps less a run of N, over N (minibatch
draw included; the run's set-up and final evaluation cancel), wall and the process's
CPU time (which a shared machine inflates less), the
ratio to eager within each round (median), and the arithmetic it stands for (forward + backward
~3x the forward's FLOP).

    source scripts/env.sh
    python benchmarks/bench_training.py [--steps 400] [--rounds 5] [--cold] [--textbook] [--dataset DIR/data/dataset.npz]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
if "--cold" in sys.argv:  # before torch is imported: inductor reads its cache dir once
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench_training_inductor_")
ROOT = Path(__file__).resolve().parents[1]
for pkg in ("hopper_common", "hopper_learning", "hopper_sim"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from hopper_learning.distill.data import DistillDataset  # noqa: E402
from hopper_learning.distill.networks import FeedbackNet, TorqueNet, feedback_losses_of, torque_loss_of  # noqa: E402
from hopper_learning.distill.train_config import load_train_config  # noqa: E402
from hopper_learning.distill.training import train_net  # noqa: E402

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


def _timed(run, kind: str, steps: int) -> tuple[float, float]:
    """ms per step of ``run(kind, n)`` (n steps), wall and CPU time of the process: a run of 2 ``steps``
    less a run of ``steps``, so what both runs do once (set-up, final evaluation) cancels."""
    clocks = []
    for n in (steps, 2 * steps):
        t0, c0 = time.perf_counter(), time.process_time()
        run(kind, n)
        clocks.append((time.perf_counter() - t0, time.process_time() - c0))
    return tuple(1e3 * (long - short) / steps for short, long in zip(*clocks))  # type: ignore[return-value]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="Adam steps per timed run")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cold", action="store_true", help="compile the fused step from an empty inductor cache")
    parser.add_argument("--textbook", action="store_true", help="also time the textbook torch loop")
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
    config = replace(base, eval_every=10**9, torque_net=replace(base.torque_net, members=MEMBERS),
                     feedback_net=replace(base.feedback_net, members=MEMBERS))

    def steps_of(c, n: int):
        return replace(c, torque_net=replace(c.torque_net, batches=n), feedback_net=replace(c.feedback_net, batches=n))

    import hopper_learning.distill.training as training

    training.validate = lambda policies, *a, **k: [{"score": 0.0} for _ in policies]  # timing the loop only
    runs = {name: (lambda kind, n, c=replace(config, step=name): train_net(kind, data, None, steps_of(c, n), progress=False))
            for name in ("fused", "eager")}
    if args.textbook:
        runs["textbook"] = lambda kind, n: _textbook(kind, data, config, n)
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; {os.cpu_count()} CPUs; "
          f"inductor cache {os.environ.get('TORCHINDUCTOR_CACHE_DIR', '(torch default)')}")
    one = steps_of(replace(config, step="fused"), 1)
    for kind in ("feedback_net", "torque_net"):  # the first fused call of each net compiles (or loads) its step
        t0, c0 = time.perf_counter(), time.process_time()
        train_net(kind, data, None, one, progress=False)
        print(f"fused step of the {kind}: first call {time.perf_counter() - t0:.1f} s wall, "
              f"{time.process_time() - c0:.1f} s CPU of this process "
              f"({'cold: from an empty cache' if args.cold else 'loaded from the cache when this code compiled before'})")
    for run in runs.values():  # warm-up: imports, allocator
        run("torque_net", args.steps)
    print(f"{len(data)} samples, {MEMBERS} members x batch {base.feedback_net.batch_size}, {args.steps} steps x "
          f"{args.rounds} rounds, 1 thread, interleaved")
    header = "".join(f"{name + ' wall/cpu [ms]':>24}" for name in runs)
    print(f"{'network':<14}{header}{'fused / eager':>15}")
    hidden = list(config.network.hidden)
    for kind, outputs in (("feedback_net", 23), ("torque_net", 2)):
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
        for _ in range(args.rounds):
            for name, run in runs.items():
                times[name].append(_timed(run, kind, args.steps))
        medians = {name: np.median(np.array(t), axis=0) for name, t in times.items()}
        ratio = float(np.median([f[0] / e[0] for f, e in zip(times["fused"], times["eager"])]))
        sizes = [7, *hidden, outputs]
        flop = 3 * 2 * MEMBERS * base.feedback_net.batch_size * sum(a * b for a, b in zip(sizes, sizes[1:]))
        cells = "".join(f"{f'{w:.3f} / {c:.3f}':>24}" for w, c in medians.values())
        print(f"{kind:<14}{cells}{ratio:>14.2f}   ({flop / 1e6:.1f} MFLOP per step: fused "
              f"{flop / medians['fused'][0] / 1e6:.2f} GFLOP/s wall)")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
