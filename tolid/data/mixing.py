"""Multi-corpus mixing: a deterministic, resumable, DDP-aware batch sampler.

For epoch ``e`` the sampler draws ``steps_per_epoch * batch_size`` slots from ``numpy`` generator
``[seed, e]``: each slot picks a corpus with probability ``weight / sum(weights)``, the corpora are walked
in a fresh permutation (repeated when a corpus is drawn more often than it has samples), and each slot gets
its own item seed. Global batch ``b`` is slots ``b*B .. (b+1)*B - 1``; rank ``r`` of ``W`` takes the
contiguous chunk ``r*B/W .. (r+1)*B/W - 1`` of it, so one process with batch ``B`` sees exactly the
samples ``W`` processes see together. :meth:`set_epoch` with ``start_batch`` resumes mid-epoch.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from .dataset import Key

__all__ = ["MixedBatchSampler"]


class MixedBatchSampler:
    """Yields per-rank batches of keys ``(corpus, sample index, seed)``.

    Args:
        sizes: samples per corpus.
        weights: sampling weight per corpus (> 0).
        batch_size: global batch size ``B`` (divisible by ``world_size``).
        seed: run seed.
        samples_per_epoch: slots per epoch (default: the total number of samples).
        rank, world_size: this process and the number of processes.
    """

    def __init__(
        self,
        sizes: list[int],
        weights: list[float],
        batch_size: int,
        seed: int,
        samples_per_epoch: int | None = None,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        if len(sizes) != len(weights) or not sizes:
            raise ValueError("one weight per corpus is needed")
        if batch_size % world_size:
            raise ValueError(f"batch size {batch_size} is not divisible by {world_size} processes")
        self.sizes = [int(s) for s in sizes]
        w = np.asarray(weights, dtype=np.float64)
        self.probs = w / w.sum()
        self.batch_size = int(batch_size)
        self.local_batch = self.batch_size // world_size
        self.seed = int(seed)
        self.samples_per_epoch = int(samples_per_epoch or sum(self.sizes))
        self.rank, self.world_size = rank, world_size
        self.steps_per_epoch = self.samples_per_epoch // self.batch_size
        self.epoch, self.start_batch = 0, 0

    def set_epoch(self, epoch: int, start_batch: int = 0) -> None:
        """Iterate epoch ``epoch`` from global batch ``start_batch`` on."""
        self.epoch, self.start_batch = int(epoch), int(start_batch)

    def epoch_keys(self, epoch: int) -> list[Key]:
        """All ``steps_per_epoch * batch_size`` slots of ``epoch`` in order."""
        n = self.steps_per_epoch * self.batch_size
        rng = np.random.default_rng([self.seed, epoch])
        corpus = rng.choice(len(self.sizes), size=n, p=self.probs)
        seeds = rng.integers(0, 2**62, size=n)
        index = np.empty(n, dtype=np.int64)
        for c, size in enumerate(self.sizes):
            slots = np.flatnonzero(corpus == c)
            reps = -(-len(slots) // size) if len(slots) else 0
            order = np.concatenate([rng.permutation(size) for _ in range(reps)]) if reps else np.zeros(0, int)
            index[slots] = order[: len(slots)]
        return [(int(c), int(i), int(s)) for c, i, s in zip(corpus, index, seeds, strict=True)]

    def __iter__(self) -> Iterator[list[Key]]:
        keys = self.epoch_keys(self.epoch)
        B, b = self.batch_size, self.local_batch
        for step in range(self.start_batch, self.steps_per_epoch):
            chunk = keys[step * B : (step + 1) * B]
            yield chunk[self.rank * b : (self.rank + 1) * b]

    def __len__(self) -> int:
        return max(self.steps_per_epoch - self.start_batch, 0)
