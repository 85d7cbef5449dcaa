"""Linear probing, finetuning and adaptation end to end on a trivially separable LiDAR-only corpus."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from tolid.downstream import (
    downstream_config,
    load_backbone,
    open_labelled,
    run_adapt,
    run_finetune,
    run_probe,
)


def test_probe_on_separable_corpus_reaches_high_miou(
    separable_corpus: Path, separable_val: Path, tmp_path: Path
):
    torch.set_num_threads(1)
    backbone = load_backbone(None, "tiny")
    train = open_labelled(f"nuscenes:{separable_corpus}", backbone.geometry)
    val = open_labelled(f"nuscenes:{separable_val}", backbone.geometry)
    assert train.rig.name == "nuscenes" and len(train.rig.channels) == 6  # LiDAR-only corpus, fixed rig
    cfg = downstream_config("tiny", ["epochs=15", "lr=0.05", "batch_size=2"])
    result = run_probe(backbone, train, val, cfg, tmp_path / "probe")
    names = result.class_names
    iou = dict(zip(names, result.iou, strict=True))
    assert result.miou > 0.9, result.confusion.table(names)
    assert iou["driveable_surface"] > 0.9 and iou["manmade"] > 0.9
    assert np.isnan(iou["car"])  # absent classes do not count
    # full resolution: every labelled point of the split is counted once
    labelled = sum(len(val.reader.sample(i).lidar.labels) for i in range(len(val)))
    assert result.confusion.matrix.sum() == labelled
    for name in ("metrics.json", "iou.md", "confusion.png", "head.pt"):
        assert (tmp_path / "probe" / name).is_file()
    assert "| **mIoU** |" in (tmp_path / "probe" / "iou.md").read_text()


def test_probe_backbone_is_frozen(separable_corpus: Path):
    backbone = load_backbone(None, "tiny")
    before = {k: v.clone() for k, v in backbone.model.state_dict().items()}
    train = open_labelled(f"nuscenes:{separable_corpus}", backbone.geometry)
    run_probe(backbone, train, train, downstream_config("tiny", ["epochs=1"]))
    after = backbone.model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # BN statistics included (eval mode)


def test_finetune_split_and_adapt(separable_corpus: Path, separable_val: Path, tmp_path: Path):
    backbone = load_backbone(None, "tiny")
    train = open_labelled(f"nuscenes:{separable_corpus}", backbone.geometry)
    val = open_labelled(f"nuscenes:{separable_val}", backbone.geometry)
    cfg = downstream_config("tiny", ["epochs=2", "augment=true", "max_points=300"])
    ft = run_finetune(backbone, train, val, cfg, "10%", tmp_path / "ft")
    assert ft.info["train_samples"] == 1  # 10 % of 4 samples, at least one
    assert (tmp_path / "ft" / "split_10pct.json").is_file() and (tmp_path / "ft" / "finetuned.pt").is_file()
    again = run_finetune(
        backbone, train, val, cfg, "10%", None, split_file=tmp_path / "ft" / "split_10pct.json"
    )
    assert again.miou == ft.miou  # fixed split, deterministic training
    src = open_labelled(f"nuscenes:{separable_corpus}", backbone.geometry, "shared10")
    tgt = open_labelled(f"nuscenes:{separable_val}", backbone.geometry, "shared10")
    da = run_adapt(backbone, src, tgt, downstream_config("tiny", ["epochs=6"]), tmp_path / "da")
    assert da.class_names[6] == "driveable_surface" and len(da.class_names) == 10
    assert da.miou > 0.5
