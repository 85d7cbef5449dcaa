"""DINOv2-compatible ViT: official key layout, strict checkpoint loading, HF conversion, pos-embed
interpolation, token order and block-by-block execution."""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from tolid.models.vit import (
    VIT_CONFIGS,
    build_vit,
    convert_hf_dinov2_state_dict,
    interpolate_pos_embed,
    normalize_images,
)

# The published architectures: (embed_dim, depth, heads, ffn, ffn hidden)
OFFICIAL = {
    "vits14": (384, 12, 6, "mlp", 1536),
    "vitb14": (768, 12, 12, "mlp", 3072),
    "vitl14": (1024, 24, 16, "mlp", 4096),
    "vitg14": (1536, 40, 24, "swiglu", 4096),
}
ALL_OFFICIAL = [n + s for n in OFFICIAL for s in ("", "_reg4")]


def official_layout(dim: int, depth: int, ffn: str, hidden: int, regs: int, grid: int = 37) -> dict:
    """Key -> shape of an official ``dinov2_vit*14*_pretrain.pth`` file, from the published layout."""
    shapes: dict[str, tuple[int, ...]] = {
        "cls_token": (1, 1, dim),
        "pos_embed": (1, 1 + grid * grid, dim),
        "mask_token": (1, dim),
        "patch_embed.proj.weight": (dim, 3, 14, 14),
        "patch_embed.proj.bias": (dim,),
        "norm.weight": (dim,),
        "norm.bias": (dim,),
    }
    if regs:
        shapes["register_tokens"] = (1, regs, dim)
    for i in range(depth):
        b = f"blocks.{i}."
        shapes.update(
            {
                b + "norm1.weight": (dim,),
                b + "norm1.bias": (dim,),
                b + "attn.qkv.weight": (3 * dim, dim),
                b + "attn.qkv.bias": (3 * dim,),
                b + "attn.proj.weight": (dim, dim),
                b + "attn.proj.bias": (dim,),
                b + "ls1.gamma": (dim,),
                b + "norm2.weight": (dim,),
                b + "norm2.bias": (dim,),
                b + "ls2.gamma": (dim,),
            }
        )
        if ffn == "mlp":
            shapes.update(
                {
                    b + "mlp.fc1.weight": (hidden, dim),
                    b + "mlp.fc1.bias": (hidden,),
                    b + "mlp.fc2.weight": (dim, hidden),
                    b + "mlp.fc2.bias": (dim,),
                }
            )
        else:
            shapes.update(
                {
                    b + "mlp.w12.weight": (2 * hidden, dim),
                    b + "mlp.w12.bias": (2 * hidden,),
                    b + "mlp.w3.weight": (dim, hidden),
                    b + "mlp.w3.bias": (dim,),
                }
            )
    return shapes


def swiglu_hidden(dim: int) -> int:
    return (int(4 * dim * 2 / 3) + 7) // 8 * 8


def random_checkpoint(layout: dict, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {k: torch.randn(s, generator=g) for k, s in layout.items()}


@pytest.mark.parametrize("name", ALL_OFFICIAL)
def test_full_size_layout_matches_official(name: str) -> None:
    dim, depth, _, ffn, hidden = OFFICIAL[name.removesuffix("_reg4")]
    with torch.device("meta"):
        model = build_vit(name)
    got = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    want = official_layout(dim, depth, ffn, hidden, 4 if name.endswith("_reg4") else 0)
    assert got == want


@pytest.mark.parametrize("name", [*ALL_OFFICIAL, "vitt14", "vitm14_reg4"])
def test_reduced_checkpoint_loads_strictly(name: str, tmp_path: Path) -> None:
    """A file in the official layout, at a reduced width/depth of the same family, loads with strict=True."""
    cfg = VIT_CONFIGS[name]
    dim, depth, heads = 24, 2, 2
    hidden = swiglu_hidden(dim) if cfg.ffn == "swiglu" else 4 * dim
    layout = official_layout(dim, depth, cfg.ffn, hidden, cfg.num_register_tokens)
    state = random_checkpoint(layout)
    path = tmp_path / f"dinov2_{name}_pretrain.pth"
    torch.save(state, path)
    model = build_vit(name, checkpoint=path, embed_dim=dim, depth=depth, num_heads=heads)
    for k, v in model.state_dict().items():
        assert torch.equal(v, state[k]), k


def test_checkpoint_wrappers_and_errors(tmp_path: Path) -> None:
    cfg = VIT_CONFIGS["vitt14"]
    state = random_checkpoint(official_layout(cfg.embed_dim, cfg.depth, "mlp", 4 * cfg.embed_dim, 0))
    ref = build_vit("vitt14")
    ref.load_state_dict(state)
    cases = {
        "model.pth": {"model": state, "epoch": 3},
        "teacher.pth": {"teacher": {f"backbone.{k}": v for k, v in state.items()}},
        "ddp.pth": {f"module.{k}": v for k, v in state.items()},
    }
    for fname, obj in cases.items():
        torch.save(obj, tmp_path / fname)
        model = build_vit("vitt14", checkpoint=tmp_path / fname)
        assert torch.equal(model.blocks[1].attn.qkv.weight, state["blocks.1.attn.qkv.weight"]), fname

    torch.save({"model": state, "teacher": state}, tmp_path / "both.pth")
    with pytest.raises(ValueError, match="single wrapper"):
        build_vit("vitt14", checkpoint=tmp_path / "both.pth")

    broken = dict(state)
    del broken["blocks.0.ls1.gamma"]
    broken["blocks.9.extra"] = torch.zeros(1)
    torch.save(broken, tmp_path / "broken.pth")
    with pytest.raises(
        ValueError, match=r"vitt14.*missing keys.*blocks\.0\.ls1\.gamma.*unexpected.*blocks\.9"
    ):
        build_vit("vitt14", checkpoint=tmp_path / "broken.pth")

    torch.save(state, tmp_path / "small.pth")
    with pytest.raises(ValueError, match=r"vitt14_reg4.*missing keys.*register_tokens"):
        build_vit("vitt14_reg4", checkpoint=tmp_path / "small.pth")
    with pytest.raises(ValueError, match="shape mismatches"):
        build_vit("vitt14", checkpoint=tmp_path / "small.pth", embed_dim=16)
    with pytest.raises(FileNotFoundError, match="not found"):
        build_vit("vitt14", checkpoint=tmp_path / "nope.pth")
    with pytest.raises(ValueError, match="unknown ViT"):
        build_vit("vitx14")


def to_hf(state: dict[str, torch.Tensor], depth: int, swiglu: bool) -> dict[str, torch.Tensor]:
    """Official -> Hugging Face ``Dinov2Model`` names, written from the HF layout."""
    hf = {
        "embeddings.cls_token": state["cls_token"],
        "embeddings.mask_token": state["mask_token"],
        "embeddings.position_embeddings": state["pos_embed"],
        "embeddings.patch_embeddings.projection.weight": state["patch_embed.proj.weight"],
        "embeddings.patch_embeddings.projection.bias": state["patch_embed.proj.bias"],
        "layernorm.weight": state["norm.weight"],
        "layernorm.bias": state["norm.bias"],
    }
    if "register_tokens" in state:
        hf["embeddings.register_tokens"] = state["register_tokens"]
    for i in range(depth):
        o, h = f"blocks.{i}.", f"encoder.layer.{i}."
        for kind in ("weight", "bias"):
            q, k, v = state[o + f"attn.qkv.{kind}"].chunk(3, dim=0)
            hf[h + f"attention.attention.query.{kind}"] = q
            hf[h + f"attention.attention.key.{kind}"] = k
            hf[h + f"attention.attention.value.{kind}"] = v
            hf[h + f"attention.output.dense.{kind}"] = state[o + f"attn.proj.{kind}"]
            hf[h + f"norm1.{kind}"] = state[o + f"norm1.{kind}"]
            hf[h + f"norm2.{kind}"] = state[o + f"norm2.{kind}"]
            if swiglu:
                hf[h + f"mlp.weights_in.{kind}"] = state[o + f"mlp.w12.{kind}"]
                hf[h + f"mlp.weights_out.{kind}"] = state[o + f"mlp.w3.{kind}"]
            else:
                hf[h + f"mlp.fc1.{kind}"] = state[o + f"mlp.fc1.{kind}"]
                hf[h + f"mlp.fc2.{kind}"] = state[o + f"mlp.fc2.{kind}"]
        hf[h + "layer_scale1.lambda1"] = state[o + "ls1.gamma"]
        hf[h + "layer_scale2.lambda1"] = state[o + "ls2.gamma"]
    return hf


@pytest.mark.parametrize(("ffn", "regs"), [("mlp", 0), ("swiglu", 4)])
def test_hugging_face_conversion(ffn: str, regs: int, tmp_path: Path) -> None:
    dim, depth = 24, 2
    hidden = swiglu_hidden(dim) if ffn == "swiglu" else 4 * dim
    state = random_checkpoint(official_layout(dim, depth, ffn, hidden, regs))
    hf = to_hf(state, depth, ffn == "swiglu")
    converted = convert_hf_dinov2_state_dict(hf)
    assert set(converted) == set(state)
    for k in state:
        assert torch.equal(converted[k], state[k]), k
    torch.save({f"dinov2.{k}": v for k, v in hf.items()}, tmp_path / "hf.pth")
    name = "vitg14_reg4" if regs else "vitb14"
    model = build_vit(name, checkpoint=tmp_path / "hf.pth", embed_dim=dim, depth=depth, num_heads=2)
    assert torch.equal(model.pos_embed, state["pos_embed"])


def dinov2_interpolate(pos_embed: torch.Tensor, img_hw: tuple[int, int], offset: float, antialias: bool):
    """DINOv2's interpolate_pos_encoding, transcribed with its own naming (``w, h`` = image rows, cols)."""
    w, h = img_hw
    N = pos_embed.shape[1] - 1
    class_pos_embed = pos_embed[:, 0]
    patch_pos_embed = pos_embed[:, 1:]
    dim = pos_embed.shape[-1]
    w0, h0 = w // 14, h // 14
    M = int(math.sqrt(N))
    kwargs = {}
    if offset:
        sx, sy = float(w0 + offset) / M, float(h0 + offset) / M
        kwargs["scale_factor"] = (sx, sy)
    else:
        kwargs["size"] = (w0, h0)
    patch_pos_embed = F.interpolate(
        patch_pos_embed.reshape(1, M, M, dim).permute(0, 3, 1, 2),
        mode="bicubic",
        antialias=antialias,
        **kwargs,
    )
    assert (w0, h0) == patch_pos_embed.shape[-2:]
    patch_pos_embed = patch_pos_embed.permute(0, 2, 3, 1).view(1, -1, dim)
    return torch.cat((class_pos_embed.unsqueeze(0), patch_pos_embed), dim=1)


# The official interpolation settings (dinov2/hub/backbones.py): the *_reg hub models pass
# interpolate_offset=0.0 and interpolate_antialias=True; the plain ones keep DinoVisionTransformer's
# defaults 0.1 and False. DINO v1 uses 0.1 and no antialiasing. Written here, not read from VIT_CONFIGS.
DOCUMENTED_INTERPOLATION = {"plain": (0.1, False), "reg4": (0.0, True), "dino": (0.1, False)}


def _documented(name: str) -> tuple[float, bool]:
    kind = "reg4" if name.endswith("_reg4") else "dino" if name.startswith("dino") else "plain"
    return DOCUMENTED_INTERPOLATION[kind]


@pytest.mark.parametrize("name", sorted(VIT_CONFIGS))
def test_interpolation_settings_are_the_official_ones(name: str) -> None:
    cfg = VIT_CONFIGS[name]
    assert (cfg.interpolate_offset, cfg.interpolate_antialias) == _documented(name)


@pytest.mark.parametrize("name", ["vitt14", "vitt14_reg4"])
@pytest.mark.parametrize("img_hw", [(224, 224), (280, 420), (518, 252)])
def test_pos_embed_interpolation_matches_dinov2(name: str, img_hw: tuple[int, int]) -> None:
    model = build_vit(name)
    cfg = model.cfg
    grid = (img_hw[0] // 14, img_hw[1] // 14)
    ours = model.pos_embed_for(grid)
    ref = dinov2_interpolate(model.pos_embed.detach(), img_hw, *_documented(name))
    assert ours.shape == (1, 1 + grid[0] * grid[1], cfg.embed_dim)
    torch.testing.assert_close(ours, ref, atol=1e-6, rtol=1e-6)
    assert model.pos_embed_for((37, 37)) is model.pos_embed
    assert interpolate_pos_embed(model.pos_embed, (37, 37), 0.1, False) is model.pos_embed


def test_token_order_and_patch_replacement() -> None:
    model = build_vit("vitt14_reg4")
    images = torch.randn(2, 3, 56, 84)
    seq = model.prepare_tokens(images)
    pos = model.pos_embed_for((4, 6))
    assert seq.shape == (2, 1 + 4 + 24, 32)
    torch.testing.assert_close(seq[:, 0], (model.cls_token + pos[:, :1])[:, 0].expand(2, -1))
    torch.testing.assert_close(seq[:, 1:5], model.register_tokens.expand(2, -1, -1))
    patches = model.patch_embed.proj(images).flatten(2).transpose(1, 2)
    torch.testing.assert_close(seq[:, 5:], patches + pos[:, 1:])
    given = torch.randn(2, 24, 32)
    seq2 = model.tokens_from_patches(given, (4, 6))
    torch.testing.assert_close(seq2[:, 5:], given + pos[:, 1:])
    with pytest.raises(ValueError, match="grid"):
        model.tokens_from_patches(given, (5, 5))


def test_block_by_block_equals_full_and_attention_formula() -> None:
    model = build_vit("vitt14").eval()
    images = torch.randn(2, 3, 42, 42)
    full = model.forward_features(images)
    seq = model.prepare_tokens(images)
    seq = model.forward_blocks(seq, 0, 1)
    seq = model.forward_blocks(seq, 1, 4)
    split = model.split_tokens(seq)
    for key in ("cls", "patches"):
        torch.testing.assert_close(split[key], full[key])
    assert full["patches"].shape == (2, 9, 32) and full["registers"].shape == (2, 0, 32)
    torch.testing.assert_close(model(images), full["cls"])
    # the attention is DINOv2's: qkv reshaped (B, T, 3, heads, d)
    attn = model.blocks[0].attn
    x = torch.randn(2, 10, 32)
    B, T, D = x.shape
    qkv = attn.qkv(x).reshape(B, T, 3, 2, D // 2).permute(2, 0, 3, 1, 4)
    q, k, v = qkv[0] * (D // 2) ** -0.5, qkv[1], qkv[2]
    ref = attn.proj(((q @ k.transpose(-2, -1)).softmax(-1) @ v).transpose(1, 2).reshape(B, T, D))
    torch.testing.assert_close(attn(x), ref, atol=1e-5, rtol=1e-5)


def test_normalize_images_and_seeded_init(caplog: pytest.LogCaptureFixture) -> None:
    img = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1).expand(1, 3, 2, 2)
    torch.testing.assert_close(normalize_images(img), torch.zeros(1, 3, 2, 2))
    torch.testing.assert_close(
        normalize_images(torch.ones(1, 3, 1, 1)).flatten()[0], torch.tensor(0.515 / 0.229)
    )
    state = torch.random.get_rng_state()
    with caplog.at_level(logging.WARNING):
        a, b = build_vit("vitt14", seed=3), build_vit("vitt14", seed=3)
    assert torch.equal(torch.random.get_rng_state(), state)
    assert torch.equal(a.pos_embed, b.pos_embed) and not torch.equal(
        a.pos_embed, build_vit("vitt14").pos_embed
    )
    assert "random initialisation" in caplog.text


# ------------------------------------------------------------------------------------------- DINO (v1)


def dino_v1_layout(dim: int = 384, depth: int = 12, patch: int = 8, grid: int = 28) -> dict:
    """Key -> shape of the official ``dino_deitsmall8_pretrain.pth`` (facebookresearch/dino
    ``vision_transformer.vit_small(patch_size=8, num_classes=0)``): no LayerScale, registers or mask token,
    ``pos_embed`` with the CLS position, ``norm`` at the end, no head."""
    shapes: dict[str, tuple[int, ...]] = {
        "cls_token": (1, 1, dim),
        "pos_embed": (1, 1 + grid * grid, dim),
        "patch_embed.proj.weight": (dim, 3, patch, patch),
        "patch_embed.proj.bias": (dim,),
        "norm.weight": (dim,),
        "norm.bias": (dim,),
    }
    for i in range(depth):
        b = f"blocks.{i}."
        for name, shape in {
            "norm1.weight": (dim,),
            "norm1.bias": (dim,),
            "attn.qkv.weight": (3 * dim, dim),
            "attn.qkv.bias": (3 * dim,),
            "attn.proj.weight": (dim, dim),
            "attn.proj.bias": (dim,),
            "norm2.weight": (dim,),
            "norm2.bias": (dim,),
            "mlp.fc1.weight": (4 * dim, dim),
            "mlp.fc1.bias": (4 * dim,),
            "mlp.fc2.weight": (dim, 4 * dim),
            "mlp.fc2.bias": (dim,),
        }.items():
            shapes[b + name] = shape
    return shapes


def dino_v1_reference_cls(state: dict[str, torch.Tensor], images: torch.Tensor, heads: int) -> torch.Tensor:
    """DINO v1 forward written from its published definition: patch conv, CLS, bicubic pos-embed
    interpolation with the +0.1 offset, pre-norm blocks without LayerScale, final norm, CLS token."""
    dim = state["cls_token"].shape[-1]
    p = state["patch_embed.proj.weight"].shape[-1]
    x = F.conv2d(images, state["patch_embed.proj.weight"], state["patch_embed.proj.bias"], stride=p)
    h, w = x.shape[-2:]
    x = torch.cat([state["cls_token"].expand(len(images), -1, -1), x.flatten(2).transpose(1, 2)], 1)
    pos = state["pos_embed"]
    m = int(math.sqrt(pos.shape[1] - 1))
    grid = pos[:, 1:].reshape(1, m, m, dim).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, scale_factor=((h + 0.1) / m, (w + 0.1) / m), mode="bicubic")
    x = x + torch.cat([pos[:, :1], grid.permute(0, 2, 3, 1).reshape(1, h * w, dim)], 1)
    depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("blocks."))

    def ln(t: torch.Tensor, key: str) -> torch.Tensor:
        return F.layer_norm(t, (dim,), state[key + ".weight"], state[key + ".bias"], eps=1e-6)

    for i in range(depth):
        b = f"blocks.{i}."
        y = ln(x, b + "norm1")
        qkv = F.linear(y, state[b + "attn.qkv.weight"], state[b + "attn.qkv.bias"])
        q, k, v = qkv.view(len(x), -1, 3, heads, dim // heads).permute(2, 0, 3, 1, 4)
        attn = ((q @ k.transpose(-2, -1)) * (dim // heads) ** -0.5).softmax(-1)
        y = (attn @ v).transpose(1, 2).reshape(len(x), -1, dim)
        x = x + F.linear(y, state[b + "attn.proj.weight"], state[b + "attn.proj.bias"])
        y = F.gelu(F.linear(ln(x, b + "norm2"), state[b + "mlp.fc1.weight"], state[b + "mlp.fc1.bias"]))
        x = x + F.linear(y, state[b + "mlp.fc2.weight"], state[b + "mlp.fc2.bias"])
    return ln(x, "norm")[:, 0]


def test_dino_vits8_layout_matches_the_official_checkpoint() -> None:
    cfg = VIT_CONFIGS["dino_vits8"]
    assert (cfg.embed_dim, cfg.depth, cfg.num_heads, cfg.patch_size, cfg.grid_size) == (384, 12, 6, 8, 28)
    assert (cfg.interpolate_offset, cfg.interpolate_antialias, cfg.num_register_tokens) == (0.1, False, 0)
    with torch.device("meta"):
        model = build_vit("dino_vits8")
    assert {k: tuple(v.shape) for k, v in model.state_dict().items()} == dino_v1_layout()
    assert sum(p.numel() for p in model.parameters()) == 21_670_272  # DINO ViT-S/8


def test_dino_vits8_checkpoint_loads_strictly_and_matches_the_reference(tmp_path: Path) -> None:
    """A reduced-depth file in the official key layout (full width, patch 8, 28 x 28 positions) loads with
    strict=True and the model computes what DINO's definition computes; a stray key is a one-line
    UserError naming it."""
    from tolid.models.vit import CheckpointMismatchError
    from tolid_sim.errors import UserError

    state = {k: 0.05 * v for k, v in random_checkpoint(dino_v1_layout(depth=2), seed=3).items()}
    for k in state:
        if k.endswith(("norm1.weight", "norm2.weight")) or k == "norm.weight":
            state[k] = 1.0 + state[k]
    path = tmp_path / "dino_deitsmall8_pretrain.pth"
    torch.save(state, path)
    model = build_vit("dino_vits8", checkpoint=path, depth=2)
    for k, v in model.state_dict().items():
        assert torch.equal(v, state[k]), k
    images = normalize_images(torch.rand(2, 3, 24, 32, generator=torch.Generator().manual_seed(0)))
    out = model.forward_features(images)
    assert out["patches"].shape == (2, 3 * 4, 384) and out["registers"].shape == (2, 0, 384)
    torch.testing.assert_close(out["cls"], dino_v1_reference_cls(state, images, 6), atol=1e-4, rtol=1e-4)

    for extra in ("blocks.0.ls1.gamma", "mask_token"):  # DINOv2 keys have no place in a DINO v1 model
        torch.save({**state, extra: torch.zeros(384)}, tmp_path / "bad.pth")
        with pytest.raises(
            UserError, match=rf"dino_vits8; unexpected keys \(1\): {re.escape(extra)}$"
        ) as err:
            build_vit("dino_vits8", checkpoint=tmp_path / "bad.pth", depth=2)
        assert isinstance(err.value, CheckpointMismatchError) and "\n" not in str(err.value)
    renamed = {("blocks.1.attn.qkv.w" if k == "blocks.1.attn.qkv.weight" else k): v for k, v in state.items()}
    torch.save(renamed, tmp_path / "renamed.pth")
    with pytest.raises(UserError, match=r"missing keys \(1\): blocks\.1\.attn\.qkv\.weight; unexpected"):
        build_vit("dino_vits8", checkpoint=tmp_path / "renamed.pth", depth=2)
    with pytest.raises(UserError, match=r"shape mismatches \(1\): pos_embed: checkpoint \(1, 785, 384\)"):
        build_vit("dino_vits8", checkpoint=path, depth=2, img_size=448)


def test_mlp_uses_exact_gelu() -> None:
    """DINOv2's Mlp uses ``nn.GELU()`` (erf form): GELU(x) = x * Phi(x), not the tanh approximation."""
    model = build_vit("vitt14")
    mlp = model.blocks[0].mlp
    with torch.no_grad():
        mlp.fc1.weight.copy_(torch.eye(128, 32))
        mlp.fc1.bias.zero_()
        mlp.fc2.weight.copy_(torch.eye(32, 128))
        mlp.fc2.bias.zero_()
    x = torch.linspace(-3, 3, 32).view(1, 1, 32)
    exact = x * 0.5 * (1 + torch.erf(x / math.sqrt(2)))
    torch.testing.assert_close(mlp(x), exact, atol=1e-6, rtol=0)
    one = torch.zeros(1, 1, 32)
    one[..., 0] = 1.0
    assert abs(float(mlp(one)[..., 0].detach()) - 0.8413447460685429) < 1e-6  # tanh form: 0.8411920
