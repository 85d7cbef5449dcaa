"""Training of TOLiD: the pretraining loop, run configuration, schedules, checkpoints, DDP, run logs."""

from .checkpoint import (
    check_state_dict,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from .config import PretrainConfig, apply_overrides, load_config, validate_config
from .ddp import DistEnv, init_distributed, shutdown_distributed
from .pretrain import (
    Pretrainer,
    PretrainResult,
    build_data,
    build_loader,
    build_models,
    pretrain,
    run_pretrain,
)
from .schedule import make_scheduler, warmup_cosine

__all__ = [
    "DistEnv",
    "PretrainConfig",
    "PretrainResult",
    "Pretrainer",
    "apply_overrides",
    "build_data",
    "build_loader",
    "build_models",
    "check_state_dict",
    "init_distributed",
    "latest_checkpoint",
    "list_checkpoints",
    "load_checkpoint",
    "load_config",
    "make_scheduler",
    "pretrain",
    "run_pretrain",
    "save_checkpoint",
    "shutdown_distributed",
    "validate_config",
    "warmup_cosine",
]
