"""The distillation's training data as tensors, and each ensemble member's seeded minibatch stream
(paper Section IV, "Training procedure": minibatches of the recorded states and their iLQR labels)."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from hopper_learning.distill.data import DistillDataset
from hopper_learning.distill.networks import TorqueNet


class TrainingTensors:
    """A data set's states and labels as tensors of one dtype."""


    def __init__(self, data: DistillDataset, dtype: torch.dtype) -> None:
        as_t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=dtype)  # noqa: E731
        self.x, self.g, self.k = as_t(data.states), as_t(data.g), as_t(data.k)
        self.K, self.x_hat = as_t(data.K), as_t(data.x_hat)

    def samples(self, net_class: type) -> Tensor:
        """(N, F): per sample the state and then the labels of ``net_class`` (the features of
        ``NetEnsemble.loss_and_grad``'s batch, in its order)."""
        labels = [self.g] if net_class is TorqueNet else [self.k, self.K.reshape(len(self.K), -1), self.x_hat]
        return torch.cat([self.x, *labels], dim=1).contiguous()


class Minibatches:
    """Each member's minibatch stream: member e draws its indices (and floor shifts) from its own
    generator, as a lone net of seed ``seed + e`` would, into one feature-major (E, F, M) block.

    Where the samples come from depends on their width. A column gather from the feature-major
    table touches a cache line per feature and sample; for the feedback net's 30 features, rows of
    a sample-major table (one or two lines per sample) transposed once are faster: the loop's step
    took 0.84-0.93 of the time with them, the torque net's (9 features) 1.03-1.04, so it keeps the
    columns (A/B in one process, AMD EPYC). Either way the block holds the same numbers."""

    SAMPLE_MAJOR_ABOVE = 16  # features per sample (a 64-byte cache line of float32)

    def __init__(self, samples: Tensor, seeds: Sequence[int], batch_size: int, shift: float,
                 shifted_rows: Sequence[int]) -> None:
        self.generators = [torch.Generator().manual_seed(seed) for seed in seeds]
        self.batch_size, self.shift, self.shifted_rows = batch_size, shift, list(shifted_rows)
        members, features = len(self.generators), samples.shape[1]
        self.sample_major = features > self.SAMPLE_MAJOR_ABOVE
        self.set_samples(samples)
        self.block = torch.empty(members, features, batch_size, dtype=samples.dtype)
        if self.sample_major:
            self.rows = torch.empty(members * batch_size, features, dtype=samples.dtype)
            # numpy's strided copy transposes the (E, M, F) rows ~2x faster than torch's copy_
            self._rows_np, self._block_np = self.rows.numpy(), self.block.numpy()

    def set_samples(self, samples: Tensor) -> None:
        """Draw from ``samples`` (N, F) from now on (DAgger's grown training set)."""
        self.count = len(samples)
        self.table = samples.contiguous() if self.sample_major else samples.T.contiguous()

    def draw(self) -> Tensor:
        """The next minibatch of every member, (E, F, M); the same tensor, refilled, on every call."""
        m = self.batch_size
        indices, shifts = [], []
        for g in self.generators:  # per generator: the indices, then the shifts, as a lone net draws them
            indices.append(torch.randint(self.count, (m,), generator=g))
            if self.shift > 0.0:
                shifts.append(self.shift * (2.0 * torch.rand(m, generator=g, dtype=self.table.dtype) - 1.0))
        if self.sample_major:
            torch.index_select(self.table, 0, torch.cat(indices), out=self.rows)
            np.copyto(self._block_np, self._rows_np.reshape(len(indices), m, -1).transpose(0, 2, 1))
        else:
            for e, index in enumerate(indices):
                torch.index_select(self.table, 1, index, out=self.block[e])
        for e, shift in enumerate(shifts):
            self.block[e, self.shifted_rows] += shift
        return self.block
