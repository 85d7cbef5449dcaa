"""Benchmark: Frustum Pooling / Attention on the incidence list vs a padded dense implementation.

For each number of incidences ``I`` this times the forward + backward pass of FP (Eq. 3) and FA (Eqs. 4-6)
and measures its peak memory, for the segment implementation of ``tolid.models.frustum`` and for a padded
baseline that packs every frustum into a ``(V*h*w, P_max)`` table (``P_max`` = the largest frustum). Both
compute the same result (checked). Ratios are measured side by side in one run.

Peak memory is the growth of the process's peak resident set (``VmHWM``, reset through
``/proc/self/clear_refs``) during one forward + backward, with glibc told to return large blocks to the
system at once; without ``/proc`` it falls back to the bytes autograd saves for backward.

Incidences: ``V`` views of a ``grid x grid`` token grid; 10% of the points are seen by two views; patch
rows follow a band around the horizon (as LiDAR points do), so frustum sizes are uneven; the table shows
the largest and the mean frustum (``max/mean``): padded memory grows with ``V*h*w*P_max``, the segment
version with ``I``.

    .venv/bin/python bench/frustum.py                     # 20k, 100k, 400k incidences
    .venv/bin/python bench/frustum.py --sizes 20000,50000 --dim 256
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor

from tolid.models.frustum import FrustumAttention, FrustumIndex, FrustumPooling

# ----------------------------------------------------------------------------------------------- memory

_STATUS = Path("/proc/self/status")
_CLEAR = Path("/proc/self/clear_refs")


def _malloc_mode(measure: bool) -> None:
    """``measure``: glibc hands blocks over 64 KiB straight back to the system, so RSS follows the live
    tensors; otherwise blocks up to 32 MiB are reused from the heap (faster, used while timing)."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 64 * 1024 if measure else 32 * 2**20)  # M_MMAP_THRESHOLD (fixed: not dynamic)
        libc.mallopt(-1, 128 * 1024 if measure else 64 * 2**20)  # M_TRIM_THRESHOLD
        if measure:
            libc.malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _status_kib(field: str) -> int:
    for line in _STATUS.read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def _rss_tracking() -> bool:
    try:
        _CLEAR.write_text("5")
        _status_kib("VmHWM")
        return True
    except OSError:
        return False


def measure_peak(fn: Callable[[], None], use_rss: bool) -> float:
    """Peak extra memory in MiB during ``fn()``."""
    gc.collect()
    if use_rss:
        _malloc_mode(measure=True)
        _CLEAR.write_text("5")  # reset VmHWM to the current RSS
        base = _status_kib("VmRSS")
        fn()
        peak = _status_kib("VmHWM") - base
        _malloc_mode(measure=False)
        return peak / 1024.0
    total = 0

    def pack(t: Tensor) -> Tensor:
        nonlocal total
        total += t.numel() * t.element_size()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        fn()
    return total / 2**20


# ------------------------------------------------------------------------------------------ incidences


def make_incidences(num_inc: int, views: int, grid: int, seed: int = 0) -> tuple[FrustumIndex, int]:
    g = torch.Generator().manual_seed(seed)
    num_points = int(round(num_inc / 1.1))
    extra = num_inc - num_points
    point_idx = torch.cat([torch.arange(num_points), torch.randperm(num_points, generator=g)[:extra]])
    view_idx = torch.randint(0, views, (num_inc,), generator=g)
    row = (torch.randn(num_inc, generator=g) * grid * 0.12 + grid * 0.6).round().clamp(0, grid - 1).long()
    col = torch.randint(0, grid, (num_inc,), generator=g)
    index = FrustumIndex.build(point_idx, view_idx, row * grid + col, views, (grid, grid), num_points)
    return index, num_points


def padded_table(index: FrustumIndex, num_points: int) -> Tensor:
    """``(S, P_max)`` point rows per frustum, padded with ``num_points`` (a zero feature row)."""
    order = torch.argsort(index.seg, stable=True)
    seg_sorted = index.seg[order]
    starts = torch.cumsum(index.counts, 0) - index.counts
    rank = torch.arange(seg_sorted.numel()) - starts[seg_sorted]
    p_max = int(index.counts.max())
    table = torch.full((index.num_segments, p_max), num_points, dtype=torch.int64)
    table[seg_sorted, rank] = index.point_idx[order]
    return table


# ---------------------------------------------------------------------------------- padded baselines


def gather_padded(x: Tensor, table: Tensor) -> Tensor:
    """``x (N, C)`` rows per frustum: ``(S, P_max, C)``, zero rows as padding."""
    x_pad = torch.cat([x, x.new_zeros(1, x.shape[1])])
    return x_pad.index_select(0, table.view(-1)).view(*table.shape, x.shape[1])


def dense_pooling(mod: FrustumPooling, f: Tensor, table: Tensor, index: FrustumIndex) -> Tensor:
    padded = gather_padded(f, table)  # (S, P_max, C_w)
    mean = padded.sum(1) / index.counts.clamp(min=1).to(f.dtype).unsqueeze(1)
    z = mod.proj(mean)
    z = torch.where(index.mask.view(-1, 1), z, mod.empty_token.expand_as(z))
    return z.view(index.num_views, -1, z.shape[-1])


def dense_attention(
    mod: FrustumAttention, z: Tensor, f: Tensor, table: Tensor, index: FrustumIndex
) -> Tensor:
    V, P, D = z.shape
    H, d = mod.num_heads, mod.head_dim
    S, p_max = table.shape
    g = mod.proj(f)
    k = gather_padded(mod.k(g), table).view(S, p_max, H, d)
    v = gather_padded(mod.v(g), table).view(S, p_max, H, d)
    q = mod.q(z.reshape(S, D)).view(S, H, d)
    scores = torch.einsum("shd,sphd->shp", q, k) / math.sqrt(d)
    valid = (torch.arange(p_max).view(1, -1) < index.counts.view(-1, 1)).unsqueeze(1)  # (S, 1, P_max)
    attn = scores.masked_fill(~valid, -1e30).softmax(-1)
    dz = torch.einsum("shp,sphd->shd", attn, v).reshape(S, D)
    mask = index.mask.view(-1, 1)
    return (z.reshape(S, D) + torch.where(mask, mod.norm(dz), torch.zeros_like(dz))).view(V, P, D)


# --------------------------------------------------------------------------------------------- driver


def run_case(
    num_inc: int, args: argparse.Namespace, use_rss: bool
) -> list[tuple[str, str, str, float, float, float, float]]:
    index, num_points = make_incidences(num_inc, args.views, args.grid)
    table = padded_table(index, num_points)
    p_max = table.shape[1]
    p_mean = num_inc / int(index.mask.sum())  # mean frustum size over occupied patches
    torch.manual_seed(0)
    fp = FrustumPooling(args.dim, args.dim)
    fa = FrustumAttention(args.dim, args.dim, args.heads)
    f = torch.randn(num_points, args.dim, requires_grad=True)
    z = torch.randn(args.views, args.grid * args.grid, args.dim, requires_grad=True)
    probe = torch.randn(args.views, args.grid * args.grid, args.dim)

    impls: dict[tuple[str, str], Callable[[], Tensor]] = {
        ("FP", "segment"): lambda: fp(f, index)[0],
        ("FP", "padded"): lambda: dense_pooling(fp, f, table, index),
        ("FA", "segment"): lambda: fa(z, f, index)[0],
        ("FA", "padded"): lambda: dense_attention(fa, z, f, table, index),
    }
    with torch.no_grad():
        for op in ("FP", "FA"):
            a, b = impls[(op, "segment")](), impls[(op, "padded")]()
            if not torch.allclose(a, b, atol=1e-4, rtol=1e-4):
                raise RuntimeError(f"{op}: padded and segment results differ by {float((a - b).abs().max())}")

    rows = []
    for op in ("FP", "FA"):
        res = {}
        for impl in ("segment", "padded"):
            fn = impls[(op, impl)]

            def step(fn: Callable[[], Tensor] = fn) -> None:
                (fn() * probe).sum().backward()

            est_gib = 4 * table.numel() * args.dim * (6 if op == "FA" else 3) / 2**30
            if impl == "padded" and est_gib > args.max_gib:
                res[impl] = (math.nan, math.nan)
                continue
            step()  # warm-up
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                step()
                times.append(time.perf_counter() - t0)
            mem = measure_peak(step, use_rss)
            res[impl] = (statistics.median(times) * 1e3, mem)
            f.grad = z.grad = None
            fp.zero_grad(set_to_none=True)
            fa.zero_grad(set_to_none=True)
        (ts, ms), (tp, mp) = res["segment"], res["padded"]
        rows.append((op, f"{num_inc:,}", f"{p_max}/{p_mean:.0f}", ts, ms, tp, mp))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", default="20000,100000,400000", help="comma-separated incidence counts")
    parser.add_argument("--dim", type=int, default=128, help="C_w = C_S (paper: 768)")
    parser.add_argument("--heads", type=int, default=4)
    parser.add_argument("--views", type=int, default=6)
    parser.add_argument("--grid", type=int, default=37, help="token grid side (518 / 14)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    parser.add_argument("--max-gib", type=float, default=6.0, help="skip padded runs estimated above this")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    _malloc_mode(measure=False)
    use_rss = _rss_tracking()
    sizes = [int(s) for s in args.sizes.split(",") if s]
    print(
        f"FP/FA forward+backward, float32 CPU, {torch.get_num_threads()} threads, D = C_w = {args.dim}, "
        f"{args.heads} heads, {args.views} views x {args.grid}x{args.grid} tokens; "
        f"memory = {'peak RSS growth' if use_rss else 'bytes saved for backward'}; time = median of "
        f"{args.repeats}"
    )
    head = (
        f"{'op':<3} {'incidences':>11} {'max/mean':>8} | {'seg ms':>8} {'seg MiB':>8} | {'pad ms':>8} "
        f"{'pad MiB':>8} | {'time pad/seg':>12} {'mem pad/seg':>11} | {'seg MiB/kInc':>12}"
    )
    print(head)
    print("-" * len(head))
    for num_inc in sizes:
        for op, inc, p_max, ts, ms, tp, mp in run_case(num_inc, args, use_rss):
            print(
                f"{op:<3} {inc:>11} {p_max:>8} | {ts:8.1f} {ms:8.1f} | {tp:8.1f} {mp:8.1f} | "
                f"{tp / ts:12.2f} {mp / ms:11.2f} | {ms / (num_inc / 1000):12.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
