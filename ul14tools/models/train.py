"""``ul14 train``: the paper's schedule on any device, one process or many under torchrun.

AdamW, lr 4e-4 for the backbones and 1.5 x that after them, weight decay 5e-4 (the authors'),
batch 16, 24 epochs, lr / 5 at epochs 10, 14 and 16; Hanning loss (Center-R 33, NG 15) or balance
loss. The device comes from ``--device`` (:mod:`.devices`: auto takes the first CUDA GPU, else the
CPU), mixed precision on CUDA unless ``--no-amp``. Under ``torchrun`` the data are split with a DistributedSampler
and gradients averaged by DistributedDataParallel (NCCL on GPUs, gloo on CPUs). A checkpoint after every epoch makes
``--resume`` continue exactly where training stopped.
"""
from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, replace
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from .. import atomic, splitmeta
from ..layout import read_test_split, train_split_problem
from ..outputs import Output, OutputRefused, check_outputs
from ..scoring.truth import GroundTruth
from . import PRETRAINED_FROM_TIMM
from .backbones import check_backbone
from .checkpoints import (CHECKPOINT, FORMAT, build_checked, check_resumable, load_model, read_checkpoint,  # noqa: F401
                          restore_training_state)
from .config import TrainConfig, build_model, option_problems  # noqa: F401  (re-exported: the public names)
from .dataset import UL14TrainDataset
from .devices import DEFAULT_DEVICE, DeviceChoice, choose_device
from ..outputs import WrittenRecord, existing_file_problems
from .infer import decoded_outputs
from .losses import REFERENCE_SIZE, batch_targets, scaled_center_r, weighted_bce  # noqa: F401
from .registry import model_options
from .xcorr import nearest_cell

HISTORY = "history.json"
#: How long a process waits in a collective when the run validates (``--val``): rank 0 scores
#: the val split alone while the others wait in the next collective, and a UL14-sized split
#: takes longer than the default (10 minutes for NCCL), which would end the run.
VAL_TIMEOUT = timedelta(hours=2)
#: the model options that ``ul14 train`` flags set, for messages
_OPTION_FLAGS = {"pyramid": "--no-pyramid", "branches": "--branches", "fusion": "--equal-fusion",
                 "upsample": "--no-upsample", "backbone": "--backbone", "xcorr_scale": "--xcorr-scale"}


def center_r_for(model: torch.nn.Module, map_size: int, cfg: TrainConfig) -> int:
    """Center-R (``--center-r`` or the model's: 33, FPI 1) given for a 400-pixel map, scaled to
    the heatmap's size, to the nearest odd side so that it centres on the label cell."""
    return scaled_center_r(cfg.center_r if cfg.center_r is not None else model.center_r, map_size)


def labels_on_map(labels: torch.Tensor, map_size: int, sat_size: int) -> torch.Tensor:
    """Label pixels of the satellite input -> cells of the heatmap: the same pixel when the map
    has the input's size, else the nearest cell of a correlation map (``xcorr.nearest_cell``)."""
    if map_size == sat_size:
        return labels.long()
    return nearest_cell(labels, map_size, sat_size)


def loss_on_batch(model: torch.nn.Module, uav: torch.Tensor, sat: torch.Tensor, labels: torch.Tensor,
                  cfg: TrainConfig, core: torch.nn.Module | None = None) -> torch.Tensor:
    """One forward pass and the (Hanning or balance) loss; ``core`` is the unwrapped model."""
    core = core or model
    logits = model(uav, sat)
    size = logits.shape[-1]
    cells = labels_on_map(labels, size, core.sat_size)
    target, weight = batch_targets(logits.shape[-2], size, cells[:, 0].tolist(), cells[:, 1].tolist(),
                                   center_r_for(core, size, cfg), cfg.negative_weight, cfg.hanning,
                                   device=logits.device)
    return weighted_bce(logits, target, weight)


def param_groups(model: torch.nn.Module, cfg: TrainConfig) -> list[dict[str, Any]]:
    """The backbones at ``lr``, everything after them at ``lr x head_lr_factor``."""
    backbone = {id(p) for p in model.backbone_parameters()}
    head = [p for p in model.parameters() if id(p) not in backbone]
    return [{"params": model.backbone_parameters(), "lr": cfg.lr},
            {"params": head, "lr": cfg.lr * cfg.head_lr_factor}]


def world_size() -> int:
    """How many processes train together: torchrun's WORLD_SIZE, else 1."""
    return int(os.environ.get("WORLD_SIZE", "1"))


def choose_train_device(cfg: TrainConfig, request: str = DEFAULT_DEVICE) -> DeviceChoice:
    """The device of this process (under torchrun, ``cuda:LOCAL_RANK`` for auto and cuda) and
    whether it runs mixed precision (``cfg.amp``, on CUDA only); ValueError naming ``--device``
    for a device this machine lacks."""
    local = int(os.environ.get("LOCAL_RANK", "0")) if world_size() > 1 else None
    return choose_device(request, amp=cfg.amp, local_rank=local)


def _setup_distributed(device: torch.device, validates: bool) -> tuple[int, int, bool]:
    """(world size, rank, whether this call started the process group): NCCL between GPUs,
    gloo between CPU processes; collectives wait :data:`VAL_TIMEOUT` when the run ``validates``."""
    world = world_size()
    started = False
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo",
                                **({"timeout": VAL_TIMEOUT} if validates else {}))
        started = True
    rank = dist.get_rank() if dist.is_initialized() else 0
    if device.type == "cuda":
        torch.cuda.set_device(device)
    return world, rank, started


def train_step(net: torch.nn.Module, model: torch.nn.Module, opt: torch.optim.Optimizer,
               scaler: torch.amp.GradScaler | None, batch: tuple[torch.Tensor, ...], cfg: TrainConfig,
               device: torch.device) -> torch.Tensor:
    """One optimiser step on ``batch`` (uav, sat, labels): autocast and the gradient scaler when
    ``scaler`` is given (mixed precision on CUDA). ``net`` is what runs (DDP's wrapper or the
    model), ``model`` the unwrapped model. Returns the loss, detached, on the device."""
    uav, sat, labels = batch
    uav, sat = uav.to(device, non_blocking=True), sat.to(device, non_blocking=True)
    with torch.autocast(device.type, enabled=scaler is not None):
        loss = loss_on_batch(net, uav, sat, labels, cfg, core=model)
    opt.zero_grad(set_to_none=True)
    if scaler is not None:
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
    else:
        loss.backward()
        opt.step()
    return loss.detach()


def save_checkpoint(path: Path, model: torch.nn.Module, opt: torch.optim.Optimizer,
                    sched: torch.optim.lr_scheduler.LRScheduler, scaler: torch.amp.GradScaler | None, epoch: int,
                    step: int, cfg: TrainConfig, history: list[dict[str, Any]], world: int = 1) -> None:
    """``world``: the processes that trained it; a resume needs as many (the data each process
    draws and its drop-path seeds depend on it)."""
    state = {"format": FORMAT, "config": asdict(cfg), "epoch": epoch, "step": step, "world": world,
             "model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
             "scaler": scaler.state_dict() if scaler is not None else None, "history": history}
    # durable: a crash of the machine must not cost the run its checkpoint, and with it hours
    with atomic.atomic_path(path, durable=True) as tmp:
        torch.save(state, tmp)


def run_files(out: Path) -> list[str]:
    """The files of an earlier run in a run folder: its checkpoints (any *.pt) and history."""
    if not out.is_dir():
        return []
    return sorted(p.name for p in out.iterdir() if p.suffix == ".pt" or p.name == HISTORY)


def check_run_folder(cfg: TrainConfig, resume: bool, overwrite: bool) -> None:
    """Refuse, before anything is written, a run folder that must not be written: an input, a
    split or a source tree or a place inside one, or one holding an earlier run's checkpoints
    unless ``resume`` (continue it) or ``overwrite`` (start afresh over it) says what to do."""
    out = Path(cfg.out)
    if resume and overwrite:
        raise ValueError(f"{out}: give --resume (continue the run there) or --overwrite (start a new run "
                         "over it), not both")
    inputs = [cfg.data, cfg.val, cfg.pretrained if cfg.pretrained != PRETRAINED_FROM_TIMM else None]
    check_outputs([Output(out, folder=True)], inputs=inputs)
    # the run's own files may be replaced (the flags below decide), but never be an input
    # (``--pretrained OUT/last.pt``)
    always = lambda path: True  # noqa: E731
    check_outputs([Output(out / name, ours=always) for name in (CHECKPOINT, HISTORY)], inputs=inputs)
    found = run_files(out)
    if resume and CHECKPOINT not in found:
        raise FileNotFoundError(f"{out}: no {CHECKPOINT} to resume (--resume); leave out --resume to start "
                                "a new run")
    if found and not (resume or overwrite):
        raise OutputRefused([f"refusing to write {out} (--out): it holds an earlier run ({', '.join(found)}); "
                             "pass --resume to continue it or --overwrite to start a new run over it"])


def val_files(out: Path, epochs: range) -> list[Path]:
    """The validation predictions a run writes in its folder for ``epochs`` (1-based): ours and
    the authors' decoding of each."""
    return [path for epoch in epochs for path in decoded_outputs(out / f"val-epoch{epoch}.csv", "both").values()]


def check_val_outputs(cfg: TrainConfig, first_epoch: int, resume: bool, overwrite: bool) -> None:
    """Refuse, before any work, a validation file of this run's name that the run did not write
    (:class:`outputs.WrittenRecord`), unless ``overwrite``."""
    if not cfg.val:
        return
    out = Path(cfg.out)
    hint = ("move it away (--overwrite would start a new run)" if resume
            else "pass --overwrite to replace it")
    problems = existing_file_problems(val_files(out, range(first_epoch, cfg.epochs + 1)), "--out", overwrite,
                                      WrittenRecord(out), hint=hint)
    if problems:
        raise OutputRefused(problems)


def epoch_seed(seed: int, epoch: int, rank: int) -> int:
    """torch's seed for one epoch of one process: a function of the three only."""
    return int(np.random.SeedSequence([seed, epoch, rank]).generate_state(1)[0])


# SeedSequence spawn key of the data order: a stream apart from epoch_seed's, whose entropy
# [seed, epoch, 0] (rank 0) draws what [seed, epoch] alone would
_ORDER_STREAM = (1,)


def order_seed(seed: int, epoch: int) -> int:
    """The seed of one epoch's data order, a function of (seed, epoch) only. Seeding with
    ``seed + epoch`` gave seed s in epoch e the order of seed s + 1 in epoch e - 1: the seeds of
    a plan saw the same batches shifted by an epoch, so their spread was partly shared noise."""
    return int(np.random.SeedSequence([seed, epoch], spawn_key=_ORDER_STREAM).generate_state(1)[0])


def epoch_loader(dataset, cfg: TrainConfig, epoch: int, world: int, sampler, generator):
    """One epoch's batches (this process's share), in the order of :func:`order_seed`."""
    if sampler is not None:  # a DistributedSampler orders by its seed (0 here) + its epoch
        sampler.set_epoch(order_seed(cfg.seed, epoch))
    else:
        generator.manual_seed(order_seed(cfg.seed, epoch))
    return torch.utils.data.DataLoader(dataset, batch_size=cfg.batch_size // world, sampler=sampler,
                                       shuffle=sampler is None, generator=None if sampler else generator,
                                       num_workers=cfg.workers, drop_last=len(dataset) >= cfg.batch_size)


def check_not_cut(ckpt: Path, cfg: TrainConfig, epochs_done: int, step: int, per_epoch: int) -> None:
    """A run that ``--max-steps`` ended part-way through an epoch has taken that epoch's
    schedule step without its other batches: it cannot go on exactly, so it resumes only where
    nothing is left to train (the same limit or a lower one)."""
    if step < epochs_done * per_epoch and (cfg.max_steps is None or step < cfg.max_steps):
        raise ValueError(f"{ckpt}: the run ended at step {step}, part-way through epoch {epochs_done} "
                         f"(--max-steps); it cannot be continued exactly with more steps: train a longer "
                         "run afresh (--overwrite, or another --out)")


def report_unused_pretrained(model: torch.nn.Module, path: str | Path) -> None:
    """Say which tensors of a pretrained file the model does not use (its classifier, a
    distilled DeiT's distillation token and head, PCPVT-S's fourth stage): one line on stderr."""
    unused = list(dict.fromkeys(getattr(model.sat_branch, "unused_pretrained", [])))
    if unused:
        shown = ", ".join(unused[:8]) + (f" and {len(unused) - 8} more" if len(unused) > 8 else "")
        print(f"ul14 train: --pretrained {path}: not used by {type(model).__name__}: {shown}", file=sys.stderr)


def check_options(cfg: TrainConfig) -> None:
    """The options, the model's options and its backbone, before anything is read: ValueError
    naming each problem by its flag."""
    problems = option_problems(cfg)
    known = model_options(cfg.model) if not problems else None
    unknown = [k for k in cfg.model_kwargs() if known is not None and k not in known]
    if unknown:
        flags = [_OPTION_FLAGS.get(k, k) for k in unknown]
        problems.append(f"model {cfg.model!r} has no option {', '.join(unknown)}: leave out {', '.join(flags)}")
    if problems:
        raise ValueError("; ".join(problems))
    backbone = cfg.backbone()
    if backbone is not None:
        check_backbone(backbone, cfg.pretrained)


def check_train_data(data: str | Path, val: str | Path | None = None, allow_test_split: bool = False) -> None:
    """Refuse to train on a split that ul14 built as a test split (its places are the ones a
    model is scored on, so a model trained there claims accuracy it has not earned) and to
    validate on a train split (its windows are centred on the UAV: the centre scores 100)."""
    if splitmeta.built_kind(data) == "test" and not allow_test_split:
        raise ValueError(f"{data}: --data is a test split (made by 'ul14 build test'); a model trained "
                         "on it is scored on its own training places. Give a train split ('ul14 build "
                         "train'), or pass --allow-test-split if that is what you mean")
    why = train_split_problem(val) if val is not None else None
    if why is not None:
        raise ValueError(f"--val {why}")


def check_inputs(cfg: TrainConfig) -> UL14TrainDataset:
    """Read every input before any work: the train split (its dataset is returned), the val
    split and its ground truth, and the pretrained weights' presence (read when the model is
    built, before the first step)."""
    for folder, flag in ((cfg.data, "--data"), (cfg.val, "--val")):
        if folder is not None and not Path(folder).is_dir():
            raise FileNotFoundError(f"{folder}: no such split folder ({flag})")
    if cfg.pretrained not in (None, PRETRAINED_FROM_TIMM) and not Path(cfg.pretrained).is_file():
        raise FileNotFoundError(f"{cfg.pretrained}: no such pretrained weights file (--pretrained; "
                                f"'--pretrained {PRETRAINED_FROM_TIMM}' takes timm's own)")
    dataset = UL14TrainDataset(cfg.data, cfg.sat_size, cfg.uav_size, seed=cfg.seed, augment=tuple(cfg.augment),
                               uav_input=cfg.uav_input)
    if cfg.val:
        GroundTruth.from_split(read_test_split(cfg.val))
    return dataset


def epoch_line(cfg: TrainConfig, record: dict[str, Any], lr: float) -> str:
    """The line a run prints after each epoch: loss, the backbone's lr, and the val RDS."""
    line = f"ul14 train: epoch {record['epoch']}/{cfg.epochs}: loss {record['loss']:.4f}, lr {lr:.3g}"
    if "val_rds" in record:
        line += (f", val RDS {100 * record['val_rds']:.2f} "
                 f"(authors' decoding {100 * record['val_rds_authors']:.2f})")
    return line


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False, show_progress: bool = True,
          epoch_log: bool = True, allow_test_split: bool = False, device: str = DEFAULT_DEVICE,
          recorded: TrainConfig | None = None) -> dict[str, Any]:
    """Train (or with ``resume`` continue) the run in ``cfg.out``. A run folder that holds an
    earlier run needs ``resume`` or ``overwrite``; every option, input and output is checked
    first (a test split as the training data only with ``allow_test_split``, see
    :func:`check_train_data`). ``show_progress``: a progress bar per epoch; ``epoch_log``: a line
    per epoch on stderr (:func:`epoch_line`), after one naming the device. ``device``: auto,
    cpu, cuda, cuda:N or mps (:mod:`.devices`); a device this machine lacks is refused first.
    ``recorded``: the config the checkpoints record (default ``cfg``): a caller training in a
    folder that is renamed into place afterwards (``ul14 demo``) gives ``cfg`` with the paths
    as they will be found then; it must differ from ``cfg`` in ``data``, ``val`` and ``out`` only.
    Returns the epochs, steps, history and the files written."""
    out = Path(cfg.out)
    ckpt = out / CHECKPOINT
    if recorded is not None and replace(recorded, data=cfg.data, val=cfg.val, out=cfg.out) != cfg:
        raise ValueError("recorded: only the paths (data, val, out) may differ from the config trained")
    recorded = recorded if recorded is not None else cfg
    check_options(cfg)
    choice = choose_train_device(cfg, device)
    device = choice.device
    check_train_data(cfg.data, cfg.val, allow_test_split)
    check_run_folder(cfg, resume, overwrite)
    state = None
    if resume:
        state, run_cfg = read_checkpoint(ckpt, resume=True)
        check_resumable(ckpt, run_cfg, cfg, run_world=state.get("world", 1), world=world_size())
    check_val_outputs(cfg, (state["epoch"] if resume else 0) + 1, resume, overwrite)
    dataset = check_inputs(cfg)
    world, rank, started = _setup_distributed(device, validates=bool(cfg.val))
    if cfg.batch_size % world:
        raise ValueError(f"batch size {cfg.batch_size} does not split over {world} processes")
    torch.manual_seed(cfg.seed)
    # resuming: the checkpoint's weights replace any pretrained ones, which are not read
    model = (build_checked(ckpt, replace(cfg, pretrained=None), state["model"]) if resume
             else build_model(cfg)).to(device)
    if not resume and cfg.pretrained and rank == 0:
        report_unused_pretrained(model, cfg.pretrained)
    opt = torch.optim.AdamW(param_groups(model, cfg), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=list(cfg.milestones), gamma=cfg.gamma)
    scaler = torch.amp.GradScaler("cuda") if choice.amp else None
    start_epoch, step, history, written = 0, 0, [], []
    if resume:
        restore_training_state(ckpt, state, opt, sched, scaler)
        start_epoch, step, history = state["epoch"], state["step"], state["history"]
        del state  # the weights now live in the model and the optimiser
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    sampler = torch.utils.data.DistributedSampler(dataset, seed=0) if world > 1 else None  # see epoch_loader
    generator = torch.Generator()
    if resume:
        check_not_cut(ckpt, cfg, start_epoch, step, len(epoch_loader(dataset, cfg, 0, world, sampler, generator)))
    if rank == 0 and epoch_log:  # once the model and any weights it reads are there: a refusal stays one line
        processes = f", {world} processes (DDP over {dist.get_backend()})" if dist.is_initialized() else ""
        print(f"ul14 train: {choice.line}{processes}", file=sys.stderr, flush=True)
    reached = cfg.max_steps is not None and step >= cfg.max_steps  # resumed at its limit: nothing to add
    for epoch in range(start_epoch, start_epoch if reached else cfg.epochs):
        # drop path draws from torch's generator: seeded per epoch (and process) so that a
        # resumed run draws what the uninterrupted one would
        torch.manual_seed(epoch_seed(cfg.seed, epoch, rank))
        dataset.set_epoch(epoch)
        loader = epoch_loader(dataset, cfg, epoch, world, sampler, generator)
        net.train()
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not show_progress or rank != 0)
        total, count = 0.0, 0
        for batch in bar:
            loss = train_step(net, model, opt, scaler, batch, cfg, device)
            step += 1
            total, count = total + loss.item(), count + 1
            bar.set_postfix(loss=f"{total / count:.4f}")
            if cfg.max_steps is not None and step >= cfg.max_steps:
                break
        if world > 1:  # the epoch's loss over every process's batches, not rank 0's alone
            sums = torch.tensor([total, count], dtype=torch.float64, device=device)
            dist.all_reduce(sums)
            total, count = sums[0].item(), int(sums[1].item())
        lr = opt.param_groups[0]["lr"]  # the backbones' lr during this epoch
        sched.step()
        record = {"epoch": epoch + 1, "step": step, "loss": total / max(count, 1)}
        if rank == 0 and cfg.val:
            written += validate_epoch(model, cfg, record, device)
        history.append(record)
        if rank == 0:
            save_checkpoint(ckpt, model, opt, sched, scaler, epoch + 1, step, recorded, history, world)
            atomic.write_text(out / HISTORY, json.dumps(history, indent=2) + "\n", durable=True)
            written += [ckpt, out / HISTORY]
            if epoch_log:
                print(epoch_line(cfg, record, lr), file=sys.stderr, flush=True)
        if cfg.max_steps is not None and step >= cfg.max_steps:
            break
    if dist.is_initialized():
        dist.barrier()
        if started:
            dist.destroy_process_group()
    return {"epochs": len(history), "step": step, "history": history, "checkpoint": str(ckpt),
            "written": [str(p) for p in dict.fromkeys(written)]}


def validate_epoch(model: torch.nn.Module, cfg: TrainConfig, record: dict[str, Any],
                   device: torch.device) -> list[Path]:
    """Predict the val split with both decodings from one pass (``val-epochN.csv`` ours,
    ``val-epochN-authors.csv`` theirs), score them into ``record``; the files written. They
    are recorded as the run's own (:class:`outputs.WrittenRecord`): checked before the run
    started, and replaced without ``--overwrite`` by a later try of the same run."""
    from ..scoring.api import score_files
    from .infer import predict_with_model

    out = Path(cfg.out)
    pred = out / f"val-epoch{record['epoch']}.csv"
    predict_with_model(model, cfg.val, pred, device=device, show_progress=False, overwrite=True,
                       decode="both", cfg=cfg, amp=cfg.amp)
    files = decoded_outputs(pred, "both")
    own = WrittenRecord(out)
    for path in files.values():  # both recorded at once: a kill before scoring leaves them ours
        own.add(path)
    for name, path in files.items():
        key = "val_rds" if name == "ours" else f"val_rds_{name}"
        record[key] = score_files(cfg.val, path, out=None).overall.rds_fraction  # history.json: fractions
    return list(files.values())
