"""``ul14 train``: the paper's schedule on any device, one process or many under torchrun.

AdamW, lr 4e-4 for the backbones and 1.5 x that after them, batch 16, 24 epochs, lr / 5 at
epochs 10, 14 and 16; Hanning loss (Center-R 33, NG 15) or balance loss. Mixed precision on a
GPU. Under ``torchrun`` the data are split with a DistributedSampler and gradients averaged by
DistributedDataParallel (NCCL on GPUs, gloo on CPUs). A checkpoint after every epoch makes
``--resume`` continue exactly where training stopped.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.distributed as dist
from tqdm import tqdm

from .. import atomic
from . import create_model
from .data import TrainDataset
from .losses import batch_targets, weighted_bce
from .xcorr import nearest_cell

CHECKPOINT = "last.pt"


@dataclass
class TrainConfig:
    model: str
    data: str
    out: str
    val: str | None = None
    epochs: int = 24
    batch_size: int = 16  # in total, over all processes
    lr: float = 4e-4
    head_lr_factor: float = 1.5
    milestones: tuple[int, ...] = (10, 14, 16)
    gamma: float = 0.2
    weight_decay: float = 0.05
    center_r: int | None = None  # default: the model's, scaled to its output size
    negative_weight: float = 15.0
    hanning: bool = True
    sat_size: int = 400
    uav_size: int = 128
    augment: tuple[str, ...] = ()  # data.AUGMENTATIONS; none in the paper
    pretrained: str | None = None
    model_options: dict = field(default_factory=dict)
    seed: int = 0
    workers: int = 0
    amp: bool = True  # used only on a GPU
    max_steps: int | None = None  # stop early (smoke tests, benchmarks)

    def model_kwargs(self) -> dict:
        return dict(sat_size=self.sat_size, uav_size=self.uav_size, pretrained=self.pretrained,
                    **self.model_options)


def build_model(cfg: TrainConfig):
    return create_model(cfg.model, **cfg.model_kwargs())


REFERENCE_SIZE = 400  # Center-R is given for a 400 x 400 heatmap, as in the paper


def center_r_for(model, map_size: int, cfg: TrainConfig) -> int:
    """Center-R (``--center-r`` or the model's: 33, FPI 1) given for a 400-pixel map, scaled to
    the heatmap's size and made odd so that it centres on the label cell."""
    r_ref = cfg.center_r if cfg.center_r is not None else model.center_r
    r = max(1, round(r_ref * map_size / REFERENCE_SIZE))
    return r if r % 2 else r + 1


def labels_on_map(labels: torch.Tensor, map_size: int, sat_size: int) -> torch.Tensor:
    """Label pixels of the satellite input -> cells of the heatmap: the same pixel when the map
    has the input's size, else the nearest cell of a correlation map (``xcorr.nearest_cell``)."""
    if map_size == sat_size:
        return labels.long()
    return nearest_cell(labels, map_size, sat_size)


def loss_on_batch(model, uav, sat, labels, cfg: TrainConfig, core=None) -> torch.Tensor:
    """One forward pass and the (Hanning or balance) loss; ``core`` is the unwrapped model."""
    core = core or model
    logits = model(uav, sat)
    size = logits.shape[-1]
    cells = labels_on_map(labels, size, core.sat_size)
    target, weight = batch_targets(logits.shape[-2], size, cells[:, 0].tolist(), cells[:, 1].tolist(),
                                   center_r_for(core, size, cfg), cfg.negative_weight, cfg.hanning,
                                   device=logits.device)
    return weighted_bce(logits, target, weight)


def param_groups(model, cfg: TrainConfig) -> list[dict]:
    backbone = {id(p) for p in model.backbone_parameters()}
    head = [p for p in model.parameters() if id(p) not in backbone]
    return [{"params": model.backbone_parameters(), "lr": cfg.lr},
            {"params": head, "lr": cfg.lr * cfg.head_lr_factor}]


def _setup_distributed():
    """(world size, rank, device, whether this call started the process group)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    started = False
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        started = True
    rank = dist.get_rank() if dist.is_initialized() else 0
    local = int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device(f"cuda:{local}") if torch.cuda.is_available() else torch.device("cpu")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    return world, rank, device, started


def save_checkpoint(path: Path, model, opt, sched, scaler, epoch: int, step: int, cfg: TrainConfig,
                    history: list) -> None:
    state = {"format": "ul14tools-checkpoint/1", "config": asdict(cfg), "epoch": epoch, "step": step,
             "model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
             "scaler": scaler.state_dict() if scaler is not None else None, "history": history}
    with atomic.atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_model(checkpoint: str | Path, device="cpu"):
    """The model of a checkpoint, in eval mode, and its config."""
    path = Path(checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    state = torch.load(path, map_location=device, weights_only=True)
    if not isinstance(state, dict) or state.get("format") != "ul14tools-checkpoint/1":
        raise ValueError(f"{path}: not a ul14tools checkpoint")
    cfg = TrainConfig(**{**state["config"], "pretrained": None,
                         "milestones": tuple(state["config"]["milestones"]),
                         "augment": tuple(state["config"].get("augment", ()))})
    model = build_model(cfg).to(device)
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:  # e.g. a checkpoint of an older ul14tools with other layers
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{path}: its weights do not fit the model its config describes ({first})") from exc
    from .infer import for_inference

    return for_inference(model, device), cfg


def train(cfg: TrainConfig, resume: bool = False, show_progress: bool = True) -> dict:
    world, rank, device, started = _setup_distributed()
    if cfg.batch_size % world:
        raise ValueError(f"batch size {cfg.batch_size} does not split over {world} processes")
    torch.manual_seed(cfg.seed)
    out = Path(cfg.out)
    model = build_model(cfg).to(device)
    opt = torch.optim.AdamW(param_groups(model, cfg), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=list(cfg.milestones), gamma=cfg.gamma)
    use_amp = cfg.amp and device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda") if use_amp else None
    start_epoch, step, history = 0, 0, []
    ckpt = out / CHECKPOINT
    if resume:
        if not ckpt.is_file():
            raise FileNotFoundError(f"{ckpt}: nothing to resume")
        state = torch.load(ckpt, map_location=device, weights_only=True)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        if scaler is not None and state.get("scaler"):
            scaler.load_state_dict(state["scaler"])
        start_epoch, step, history = state["epoch"], state["step"], state["history"]
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    dataset = TrainDataset(cfg.data, cfg.sat_size, cfg.uav_size, seed=cfg.seed, augment=tuple(cfg.augment))
    sampler = torch.utils.data.DistributedSampler(dataset, seed=cfg.seed) if world > 1 else None
    generator = torch.Generator().manual_seed(cfg.seed)
    for epoch in range(start_epoch, cfg.epochs):
        dataset.set_epoch(epoch)
        if sampler is not None:
            sampler.set_epoch(epoch)
        else:
            generator.manual_seed(cfg.seed + epoch)
        loader = torch.utils.data.DataLoader(dataset, batch_size=cfg.batch_size // world, sampler=sampler,
                                             shuffle=sampler is None, generator=None if sampler else generator,
                                             num_workers=cfg.workers, drop_last=len(dataset) >= cfg.batch_size)
        net.train()
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not show_progress or rank != 0)
        total, count = 0.0, 0
        for uav, sat, labels in bar:
            uav, sat = uav.to(device), sat.to(device)
            with torch.autocast(device.type, enabled=use_amp):
                loss = loss_on_batch(net, uav, sat, labels, cfg, core=model)
            opt.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(loss).backward()
                scaler.step(opt)
                scaler.update()
            else:
                loss.backward()
                opt.step()
            step += 1
            total, count = total + loss.item(), count + 1
            bar.set_postfix(loss=f"{total / count:.4f}")
            if cfg.max_steps is not None and step >= cfg.max_steps:
                break
        sched.step()
        record = {"epoch": epoch + 1, "step": step, "loss": total / max(count, 1)}
        if rank == 0 and cfg.val:
            from .infer import predict_with_model
            from ..scoring.api import score_files

            pred = out / f"val-epoch{epoch + 1}.csv"
            predict_with_model(model, cfg.val, pred, device=device, show_progress=False)
            record["val_rds"] = score_files(cfg.val, pred, out=None).overall.rds
            if show_progress:
                print(f"epoch {epoch + 1}: loss {record['loss']:.4f}, val RDS {100 * record['val_rds']:.2f}")
        history.append(record)
        if rank == 0:
            save_checkpoint(ckpt, model, opt, sched, scaler, epoch + 1, step, cfg, history)
            atomic.write_text(out / "history.json", json.dumps(history, indent=2) + "\n")
        if cfg.max_steps is not None and step >= cfg.max_steps:
            break
    if dist.is_initialized():
        dist.barrier()
        if started:
            dist.destroy_process_group()
    return {"epochs": len(history), "step": step, "history": history, "checkpoint": str(ckpt)}
