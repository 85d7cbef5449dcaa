"""Distillation losses (Eqs. 7-10) and the teacher-token standardiser."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from tolid.losses import (
    TeacherStandardizer,
    cls_loss,
    cosine_momentum,
    dist_loss,
    distillation_loss,
    masked_patch_loss,
)


def test_dist_loss_formula() -> None:
    p, q = torch.randn(7, 5), torch.randn(7, 5) * 3
    cos = (p * q).sum(-1) / (p.norm(dim=-1) * q.norm(dim=-1))
    diff = (p - q).abs()
    sl1 = torch.where(diff < 1, 0.5 * diff**2, diff - 0.5).mean(-1)
    torch.testing.assert_close(dist_loss(p, q), 0.5 * (1 - cos) + 0.5 * sl1)
    torch.testing.assert_close(dist_loss(p, p), torch.zeros(7), atol=1e-6, rtol=0)
    torch.testing.assert_close(cls_loss(p, q), dist_loss(p, q).mean())


def test_masked_patch_loss_matches_reference_and_ignores_unoccupied() -> None:
    torch.manual_seed(0)
    s = torch.randn(3, 6, 4, requires_grad=True)
    t = torch.randn(3, 6, 4)
    mask = torch.tensor([[1, 0, 1, 1, 0, 0], [0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 0]], dtype=torch.bool)
    loss = masked_patch_loss(s, t, mask)
    per_view = [dist_loss(s[v][mask[v]], t[v][mask[v]]).mean() for v in (0, 2)]  # view 1 has no support
    torch.testing.assert_close(loss, torch.stack(per_view).mean())
    loss.backward()
    assert s.grad is not None
    assert torch.equal(s.grad[~mask], torch.zeros_like(s.grad[~mask]))
    assert (s.grad[mask].abs().sum(-1) > 0).all()
    # values at unoccupied patches, even non-finite ones, do not matter
    s2, t2 = s.detach().clone(), t.clone()
    s2[~mask] = float("nan")
    t2[~mask] = 1e9
    torch.testing.assert_close(masked_patch_loss(s2, t2, mask), loss.detach())
    empty = masked_patch_loss(s, t, torch.zeros_like(mask))
    assert empty.item() == 0.0 and empty.requires_grad


def test_total_loss_is_half_sum() -> None:
    torch.manual_seed(1)
    sc, tc = torch.randn(2, 4), torch.randn(2, 4)
    sp, tp = torch.randn(2, 5, 4), torch.randn(2, 5, 4)
    mask = torch.rand(2, 5) > 0.3
    mask[:, 0] = True
    out = distillation_loss(sc, sp, tc, tp, mask)
    torch.testing.assert_close(out.cls, cls_loss(sc, tc))
    torch.testing.assert_close(out.patch, masked_patch_loss(sp, tp, mask))
    torch.testing.assert_close(out.total, 0.5 * (out.cls + out.patch))


def test_cosine_momentum_schedule() -> None:
    T = 11
    ms = [cosine_momentum(s, T) for s in range(T)]
    assert ms[0] == pytest.approx(1.0) and ms[-1] == pytest.approx(0.001)
    assert ms[5] == pytest.approx(0.5 * (1.0 + 0.001))
    assert all(a > b for a, b in zip(ms, ms[1:], strict=False))
    assert cosine_momentum(100, T) == pytest.approx(0.001)
    for s in range(T):
        assert ms[s] == pytest.approx(0.001 + 0.5 * 0.999 * (1 + math.cos(math.pi * s / (T - 1))))


def test_standardiser_statistics_follow_momentum_schedule() -> None:
    torch.manual_seed(0)
    T, D = 6, 3
    std = TeacherStandardizer(D, total_steps=T)
    ref = {
        k: (torch.zeros(D, dtype=torch.float64), torch.ones(D, dtype=torch.float64)) for k in ("cls", "patch")
    }
    for step in range(T + 2):
        cls = torch.randn(4, D) * (step + 1) + step
        patches = torch.randn(4, 9, D) * 0.5 - step
        out_cls, out_patches = std(cls, patches)
        m = cosine_momentum(step, T)
        for kind, x in (("cls", cls), ("patch", patches)):
            flat = x.reshape(-1, D).double()
            mean, sd = flat.mean(0), flat.std(0, unbiased=False)
            rm, rs = ref[kind]
            ref[kind] = (rm * (1 - m) + mean * m, rs * (1 - m) + sd * m)
            torch.testing.assert_close(
                getattr(std, f"{kind}_mean").double(), ref[kind][0], atol=1e-5, rtol=1e-5
            )
            torch.testing.assert_close(
                getattr(std, f"{kind}_std").double(), ref[kind][1], atol=1e-5, rtol=1e-5
            )
        # training mode standardises with the batch statistics
        torch.testing.assert_close(out_cls.mean(0), torch.zeros(D), atol=1e-5, rtol=0)
        torch.testing.assert_close(
            out_patches.reshape(-1, D).std(0, unbiased=False), torch.ones(D), atol=1e-4, rtol=0
        )
        assert int(std.step) == step + 1
    # after step 0 (m = 1) the running statistics were the first batch's; evaluation uses the running ones
    std.eval()
    cls = torch.randn(2, D)
    out_cls, _ = std(cls, torch.randn(2, 9, D))
    torch.testing.assert_close(out_cls, (cls - std.cls_mean) / (std.cls_std + std.eps))
    assert int(std.step) == T + 2
    assert set(std.state_dict()) == {"cls_mean", "cls_std", "patch_mean", "patch_std", "step"}


DDP_SCRIPT = """
import sys
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from tolid.losses import TeacherStandardizer


def worker(rank, world, init_file, out_dir):
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        g = torch.Generator().manual_seed(rank)
        cls = torch.randn(3 + rank, 4, generator=g) + rank
        patches = torch.randn(2, 5, 4, generator=g) * (rank + 1)
        std = TeacherStandardizer(4, total_steps=10)
        std(cls, patches)
        torch.save({"cls": cls, "patches": patches, "state": std.state_dict()}, f"{out_dir}/rank{rank}.pt")
    finally:
        dist.destroy_process_group()


if __name__ == "__main__":
    mp.start_processes(worker, args=(2, sys.argv[1], sys.argv[2]), nprocs=2, start_method="fork")
"""


def test_standardiser_reduces_statistics_across_processes(tmp_path: Path) -> None:
    script = tmp_path / "ddp_std.py"
    script.write_text(DDP_SCRIPT)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "init"), str(tmp_path)],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    cls = torch.cat([r0["cls"], r1["cls"]])
    patches = torch.cat([r0["patches"].reshape(-1, 4), r1["patches"].reshape(-1, 4)])
    for state in (r0["state"], r1["state"]):  # step 0: m = 1, running = global batch statistics
        torch.testing.assert_close(state["cls_mean"], cls.mean(0))
        torch.testing.assert_close(state["cls_std"], cls.std(0, unbiased=False))
        torch.testing.assert_close(state["patch_mean"], patches.mean(0))
        torch.testing.assert_close(state["patch_std"], patches.std(0, unbiased=False))


def test_smooth_l1_beta_is_one() -> None:
    p, q = torch.zeros(1, 2), torch.tensor([[0.5, 3.0]])
    torch.testing.assert_close(
        dist_loss(p, q) - 0.5 * (1 - F.cosine_similarity(p, q)), torch.tensor([0.5 * 1.3125])
    )
