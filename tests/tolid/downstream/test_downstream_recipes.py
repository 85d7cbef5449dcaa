"""ScaLR's downstream recipes: the probe / finetune presets, layer-wise lr decay, the schedule, drop-path."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from tolid.downstream import downstream_config, load_backbone, open_labelled, run_finetune
from tolid.downstream.config import architecture_preset, finetune_preset
from tolid.downstream.deploy import DeploymentModel, make_head
from tolid.downstream.engine import make_optimizer
from tolid.downstream.finetune import finetune_param_groups, layer_id
from tolid.models import TolidConfig, TolidModel
from tolid.models.waffleiron import DropPath
from tolid_sim.errors import UserError


def test_presets_are_scalr_configs() -> None:
    probe = downstream_config("paper")  # configs/downstream/nuscenes/WI_768_linprob.yaml
    assert (probe.epochs, probe.warmup_epochs, probe.lr, probe.min_lr, probe.weight_decay) == (
        20,
        2.0,
        1e-3,
        1e-5,
        3e-3,
    )
    assert (probe.batch_size, probe.max_points, probe.layer_decay, probe.drop_path) == (8, 20000, None, 0.0)
    ft = downstream_config("paper_finetune")  # WI_768_finetune_1p.yaml / _10p.yaml
    assert (ft.epochs, ft.warmup_epochs, ft.lr, ft.min_lr, ft.weight_decay) == (45, 4.0, 2e-3, 0.0, 0.0)
    assert (ft.layer_decay, ft.drop_path, ft.backbone_lr_scale, ft.batch_size) == (0.95, 0.2, 1.0, 8)
    full = downstream_config("paper_finetune100")  # nuscenes/WI_768_finetune_100p.yaml
    assert (full.epochs, full.warmup_epochs, full.layer_decay, full.lr, full.drop_path) == (
        25,
        2.0,
        0.99,
        2e-3,
        0.2,
    )
    assert [finetune_preset("paper", p) for p in (1, 10, 100)] == [
        "paper_finetune",
        "paper_finetune",
        "paper_finetune100",
    ]
    assert finetune_preset("tiny", 1) == "tiny" and finetune_preset("paper_finetune", 100) == "paper_finetune"
    assert [architecture_preset(p) for p in ("paper", "paper_finetune", "tiny")] == ["paper", "paper", "tiny"]
    assert downstream_config("paper_finetune", ["layer_decay=null"]).layer_decay is None
    assert downstream_config("tiny", ["layer_decay=0.9"]).layer_decay == 0.9
    for bad in ("layer_decay=abc", "layer_decay=1.5", "drop_path=1"):
        with pytest.raises(UserError):
            downstream_config("paper_finetune", [bad])


def tiny_deploy() -> tuple[DeploymentModel, torch.nn.Module]:
    model = TolidModel(TolidConfig.tiny())
    deploy = DeploymentModel(model, frozen=False)
    deploy.tolid.requires_grad_(True)
    return deploy, make_head("linear", deploy.out_channels, 3)


def test_layer_ids_follow_scalr() -> None:
    """ScaLR ``get_layer_id_for_waffleiron``: embedding 0, WaffleIron layer i -> i + 1, the rest depth + 1."""
    assert layer_id("backbone.embedding.point.weight", 48) == 0
    assert layer_id("backbone.layers.0.spatial.ffn.0.weight", 48) == 1
    assert layer_id("backbone.layers.47.channel.scale.gamma", 48) == 48
    for rest in (
        "pool.proj.weight",
        "inject.0.q.weight",
        "student.blocks.3.attn.qkv.weight",
        "student.norm.bias",
    ):
        assert layer_id(rest, 48) == 49


def test_group_learning_rate_at_a_step_equals_the_hand_computation() -> None:
    """lr(group of WaffleIron layer i, step t) = lr * 0.95 ** (D - i) * factor(t): linear warmup over
    W = round(4 / 45 * T) steps, ``(t + 1) / W``, then a cosine from 1 at step W to min_lr / lr = 0 at the
    last step T - 1."""
    deploy, head = tiny_deploy()
    cfg = downstream_config("paper_finetune")
    groups = finetune_param_groups(deploy, head, cfg)
    trainable = [p for p in [*deploy.parameters(), *head.parameters()] if p.requires_grad]
    assert sorted(id(p) for g in groups for p in g["params"]) == sorted(id(p) for p in trainable)
    D = deploy.tolid.cfg.wi_depth  # 4
    by_param = {id(p): g for g in groups for p in g["params"]}
    layer2 = by_param[id(deploy.tolid.backbone.layers[2].channel.mlp[0].weight)]  # WaffleIron layer i = 2
    embed = by_param[id(deploy.tolid.backbone.embedding.point.weight)]
    student = by_param[id(deploy.tolid.student.blocks[0].attn.qkv.weight)]
    head_g = by_param[id(head.classifier.weight)]
    bias2 = by_param[id(deploy.tolid.backbone.layers[2].channel.mlp[0].bias)]
    assert (layer2["layer"], embed["layer"], student["layer"], head_g["layer"]) == (3, 0, D + 1, D + 1)
    assert layer2["lr"] == pytest.approx(2e-3 * 0.95 ** (D - 2))
    assert embed["lr"] == pytest.approx(2e-3 * 0.95 ** (D + 1))
    assert student["lr"] == head_g["lr"] == 2e-3
    assert bias2["weight_decay"] == 0.0 and bias2["lr"] == layer2["lr"]

    steps_per_epoch = 4
    T = 45 * steps_per_epoch  # 180
    W = round(4 / 45 * T)  # 16

    def hand(step: int, i: int) -> float:
        factor = (step + 1) / W if step < W else 0.5 * (1 + math.cos(math.pi * (step - W) / (T - 1 - W)))
        return 2e-3 * 0.95 ** (D - i) * factor

    opt, sched = make_optimizer(groups, cfg, steps_per_epoch)
    gi = next(k for k, g in enumerate(opt.param_groups) if g["name"] == layer2["name"])
    gh = next(k for k, g in enumerate(opt.param_groups) if g["name"] == head_g["name"])
    seen = {}
    for step in range(T):
        seen[step] = (opt.param_groups[gi]["lr"], opt.param_groups[gh]["lr"])
        opt.step()
        sched.step()
    for step in (0, 7, 15, 16, 100, 179):
        assert seen[step][0] == pytest.approx(hand(step, 2), rel=1e-9, abs=1e-15), step
        assert seen[step][1] == pytest.approx(hand(step, D), rel=1e-9, abs=1e-15), step  # head: 0.95 ** 0
    assert seen[0][0] == pytest.approx(2e-3 * 0.95**2 / 16)  # 1.128125e-4
    assert seen[100][0] == pytest.approx(2e-3 * 0.95**2 * 0.5 * (1 + math.cos(math.pi * 84 / 163)))
    assert seen[100][0] == pytest.approx(8.590308e-4, rel=1e-6) and seen[179][0] == 0.0


def test_without_layer_decay_the_two_group_recipe() -> None:
    deploy, head = tiny_deploy()
    groups = finetune_param_groups(deploy, head, downstream_config("tiny", ["lr=0.01"]))
    assert [(g["name"], g["lr"]) for g in groups] == [("head", 0.01), ("backbone", pytest.approx(0.001))]


def test_finetuning_applies_drop_path_to_the_backbone(separable_corpus: Path, tmp_path: Path) -> None:
    """``drop_path`` reaches every WaffleIron residual branch of the finetuned copy, in training mode; the
    backbone other tasks share keeps its own rate (0)."""
    backbone = load_backbone(None, "tiny")
    train = open_labelled(f"nuscenes:{separable_corpus}", backbone.geometry)
    cfg = downstream_config("tiny", ["epochs=1", "max_points=300", "drop_path=0.2", "layer_decay=0.95"])
    calls: list[tuple[float, bool]] = []
    original = DropPath.forward

    def spy(self: DropPath, x: torch.Tensor, *args: object) -> torch.Tensor:
        calls.append((self.prob, self.training))
        return original(self, x, *args)

    DropPath.forward = spy  # type: ignore[method-assign]
    try:
        result = run_finetune(backbone, train, train, cfg, "100%", None)
    finally:
        DropPath.forward = original  # type: ignore[method-assign]
    depth = backbone.model.cfg.wi_depth
    in_training = [c for c in calls if c[1]]
    assert len(in_training) == 2 * depth * 2  # 2 branches x depth layers x 2 steps (4 samples, batch 2)
    assert all(prob == 0.2 for prob, _ in in_training)
    assert all(not training for _, training in calls[len(in_training) :])  # evaluation: no dropping
    assert {m.prob for m in backbone.model.modules() if isinstance(m, DropPath)} == {0.0}
    assert result.info["config"]["drop_path"] == 0.2 and result.info["config"]["layer_decay"] == 0.95
