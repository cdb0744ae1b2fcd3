"""Reading checkpoints and weight files safely, with one clear line for every way they go wrong.

Files are loaded with ``torch.load(weights_only=True)`` only: tensors and plain data, never
arbitrary Python objects, whose unpickling can run code. A file that needs more is refused
as it is; the loader is never relaxed for it.

A file in torch's zip format declares the size of every record in its zip index, and torch
allocates that much for each as it inflates it: a few MB can declare gigabytes. Those sizes
are checked before anything is inflated: the records that are not tensors against a fixed
bound, the tensors against what the model the file is for can hold.
"""
from __future__ import annotations

import dataclasses
import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping

import torch

from ..errors import ProblemsError
from .config import TrainConfig, build_model, config_from_stored, config_problems, resume_differences
from .registry import guess_model

FORMAT = "ul14tools-checkpoint/1"
CHECKPOINT = "last.pt"
RESUME_KEYS = {"optimizer": dict, "scheduler": dict, "epoch": int, "step": int, "history": list}
#: A checkpoint's pickle holds its config, history and the layout of its tensors, never their
#: bytes: well under a MB even for a long run. Every record that is not a tensor is held to this.
MAX_RECORD_BYTES = 64 << 20
#: What a file may hold beyond its model's tensors: with an optimiser's state, AdamW's two
#: moments per weight and a step per tensor (three times the weights is room for them); and
#: small tensors of any file (a scaler, a step count).
OPTIMIZER_SHARE = 3
SPARE_BYTES = 16 << 20
_TENSOR_RECORD = re.compile(r"[^/]+/data/[^/]+")  # torch's <archive>/data/<storage key>
_ZIP_MAGIC = b"PK\x03\x04"


class CheckpointError(ProblemsError):
    """A checkpoint or weights file cannot be used; one line naming the file and the cause."""

    what = "invalid checkpoint"
    headline = False


def _unreadable_reason(exc: Exception) -> str:
    """Why torch.load failed, in our words: torch's own text for a refused object advises
    turning the safe loader off, which we never pass on."""
    text = str(exc)
    blocked = re.search(r"GLOBAL ([\w.]+)", text)
    if isinstance(exc, pickle.UnpicklingError) and blocked:
        return (f"refused: it holds Python objects ({blocked.group(1)}), not only tensors and plain "
                "data; loading those could run code, so it is not read")
    if isinstance(exc, EOFError):
        return "it ends too early (truncated?)"
    if "central directory" in text:
        return "it is truncated or damaged (its zip index is missing)"
    return "not a PyTorch file, or damaged"


#: How many bytes the tensors of a file may take, from the file's contents without their
#: bytes (tensors on the meta device): (bytes, what they must fit, in words).
Capacity = Callable[[Any], tuple[int, str]]


def _torch_load(path: Path, device: str) -> Any:
    try:
        with warnings.catch_warnings():  # torch's notes on pickle protocols: noise to a user
            warnings.simplefilter("ignore")
            return torch.load(path, map_location=device, weights_only=True)
    except OSError:
        raise
    except Exception as exc:  # torch.load documents no error types: any failure means unreadable
        raise CheckpointError([f"{path}: {_unreadable_reason(exc)}"]) from None


def _declared_sizes(path: Path) -> tuple[int, int] | None:
    """(bytes of all tensor records, bytes of the largest other record) as the zip index of a
    file in torch's zip format declares them, nothing inflated; None for another file (torch's
    legacy format is read as a stream, and anything else torch.load refuses)."""
    with open(path, "rb") as f:
        if f.read(len(_ZIP_MAGIC)) != _ZIP_MAGIC:
            return None
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
    except (zipfile.BadZipFile, ValueError, EOFError):
        raise CheckpointError([f"{path}: it is truncated or damaged (its zip index cannot be read)"]) from None
    tensors = sum(m.file_size for m in members if _TENSOR_RECORD.fullmatch(m.filename))
    others = max((m.file_size for m in members if not _TENSOR_RECORD.fullmatch(m.filename)), default=0)
    return tensors, others


def _mib(n: int) -> str:
    return f"{n / (1 << 20):,.1f} MiB"


def safe_load(path: str | Path, what: str = "checkpoint", capacity: Capacity | None = None) -> Any:
    """``torch.load`` of a file of tensors and plain data onto the CPU; CheckpointError naming the
    file for anything that is not such a file. The sizes the file declares are checked first
    (nothing is inflated): ``capacity`` bounds those of its tensors."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError([f"{path}: is a folder, not a {what} file"])
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what} file")
    if path.stat().st_size == 0:
        raise CheckpointError([f"{path}: empty file, not a {what}"])
    declared = _declared_sizes(path)
    if declared is not None:
        tensors, largest_other = declared
        if largest_other > MAX_RECORD_BYTES:
            raise CheckpointError([f"{path}: a record other than a tensor declares {_mib(largest_other)}, more "
                                   f"than any {what} holds ({_mib(MAX_RECORD_BYTES)}); refused unread "
                                   "(a damaged or crafted file?)"])
        if capacity is not None:
            limit, fits = capacity(_torch_load(path, "meta"))  # the layout only: no tensor is read
            if tensors > limit:
                raise CheckpointError([f"{path}: its tensors declare {_mib(tensors)}, more than {fits} can "
                                       f"hold ({_mib(limit)}); refused unread (a damaged or crafted file?)"])
    return _torch_load(path, "cpu")


def tensor_bytes(module: torch.nn.Module) -> int:
    """Bytes of a model's weights and buffers (it may be on the meta device)."""
    return sum(t.numel() * t.element_size() for t in module.state_dict().values())


def file_capacity(weights: int, with_optimizer: bool) -> int:
    """Bytes of tensors a file for a model of ``weights`` bytes may hold."""
    return weights * (1 + (OPTIMIZER_SHARE if with_optimizer else 0)) + SPARE_BYTES


def first_non_finite(tensors: Mapping[str, torch.Tensor]) -> str | None:
    """The name of the first floating-point tensor holding a NaN or an infinity; None if none
    does (a diverged run saves such weights, and every prediction of theirs is the same)."""
    for name, tensor in tensors.items():
        if (tensor.is_floating_point() or tensor.is_complex()) and not bool(torch.isfinite(tensor).all()):
            return name
    return None


def _structure_problem(state: Any, resume: bool, values: bool = True) -> str | None:
    """What makes ``state`` no usable checkpoint; ``values=False`` leaves out what needs the
    tensors' bytes (a file loaded on the meta device)."""
    if not isinstance(state, dict):
        return f"not a ul14tools checkpoint (it holds a {type(state).__name__})"
    if state.get("format") != FORMAT:
        if "format" not in state:
            return "not a ul14tools checkpoint: it has no format tag (a bare state dict?)"
        return f"not a ul14tools checkpoint: its format is {state['format']!r}, not {FORMAT!r}"
    weights = state.get("model")
    if not isinstance(weights, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                                for k, v in weights.items()):
        return "its 'model' entry is not a dict of tensors"
    bad = first_non_finite(weights) if values else None
    if bad is not None:
        return f"its weight {bad} holds NaN or infinite values (did the run diverge?); it cannot be used"
    problems = config_problems(state.get("config"))
    if problems:
        return "; ".join(problems)
    if resume:
        bad = [k for k, kind in RESUME_KEYS.items() if not isinstance(state.get(k), kind)]
        world = state.get("world", 1)  # absent: a checkpoint of before it was recorded, one process
        if isinstance(world, bool) or not isinstance(world, int) or world < 1:
            bad.append("world")
        if bad:
            return f"cannot resume from it: {', '.join(bad)} missing or malformed"
    return None


def read_checkpoint(path: str | Path, resume: bool = False) -> tuple[dict[str, Any], TrainConfig]:
    """A checkpoint's contents (on the CPU) and its config, checked; ``resume`` also requires
    the optimiser, scheduler and progress entries."""
    state, cfg, _ = _read_checked(path, resume, model_on_meta=True)
    return state, cfg


def _read_checked(path: str | Path, resume: bool,
                  model_on_meta: bool) -> tuple[dict[str, Any], TrainConfig, torch.nn.Module | None]:
    """The checked contents and config of a checkpoint, and the model its config describes,
    built (without its weights) to bound what the file may hold: on the meta device, which
    allocates nothing, or for use. The model is None for a file whose tensors declare no sizes
    (torch's legacy format). A checkpoint whose structure or config is wrong is refused before
    its tensors are read."""
    built: dict[str, torch.nn.Module] = {}

    def capacity(skeleton: Any) -> tuple[int, str]:
        problem = _structure_problem(skeleton, resume, values=False)
        if problem is not None:
            raise CheckpointError([f"{path}: {problem}"])
        cfg = dataclasses.replace(config_from_stored(skeleton["config"]), pretrained=None)  # nothing fetched
        built["model"] = model = _built_on_meta(path, cfg) if model_on_meta else _built(path, cfg)
        limit = file_capacity(tensor_bytes(model), isinstance(skeleton.get("optimizer"), dict))
        return limit, f"the {cfg.model} model its config describes" + (" with its optimiser"
                                                                       if "optimizer" in skeleton else "")

    state = safe_load(path, capacity=capacity)
    problem = _structure_problem(state, resume)
    if problem is not None:
        raise CheckpointError([f"{path}: {problem}"])
    return state, config_from_stored(state["config"]), built.get("model")


def _built_on_meta(path: str | Path, cfg: TrainConfig) -> torch.nn.Module:
    try:
        with torch.device("meta"):
            return _built(path, cfg)
    except (RuntimeError, NotImplementedError):  # a model whose building reads tensor values
        return _built(path, cfg)  # its config's sizes are bounded: so is what this allocates


def weights_problem(model: torch.nn.Module, weights: Mapping[str, torch.Tensor], cfg: TrainConfig) -> str | None:
    """Why ``weights`` do not fit ``model`` (missing, unexpected, other shapes); None if they do."""
    own = model.state_dict()
    missing = [k for k in own if k not in weights]
    unexpected = [k for k in weights if k not in own]
    reshaped = [k for k in own if k in weights and weights[k].shape != own[k].shape]
    if not (missing or unexpected or reshaped):
        return None
    parts = [f"{len(names)} {label} (first: {names[0]})" for names, label in
             ((missing, "missing"), (unexpected, "unexpected"), (reshaped, "of another shape")) if names]
    guess = guess_model(weights)  # by the layers only one registered model has
    hint = f"; they look like a {guess} model's" if guess not in (None, cfg.model) else ""
    return f"its weights do not fit the {cfg.model} model its config describes: {', '.join(parts)}{hint}"


def _built(path: str | Path, cfg: TrainConfig) -> torch.nn.Module:
    try:
        return build_model(cfg)
    except (TypeError, ValueError, KeyError) as exc:  # e.g. an unknown model option
        raise CheckpointError([f"{path}: its config describes no model we can build ({exc})"]) from None


def build_checked(path: str | Path, cfg: TrainConfig, weights: Mapping[str, torch.Tensor],
                  model: torch.nn.Module | None = None) -> torch.nn.Module:
    """The model ``cfg`` describes (``model``, if it is built already) with ``weights`` loaded;
    CheckpointError if that fails."""
    model = model if model is not None else _built(path, cfg)
    problem = weights_problem(model, weights, cfg)
    if problem is None:
        try:
            model.load_state_dict(weights)
        except RuntimeError as exc:
            problem = f"its weights cannot be loaded ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
    if problem is not None:
        raise CheckpointError([f"{path}: {problem}"])
    return model


def load_model(checkpoint: str | Path, device: str | torch.device = "cpu") -> tuple[torch.nn.Module, TrainConfig]:
    """The model of a checkpoint, in eval mode, and its config."""
    from .infer import for_inference

    state, cfg, model = _read_checked(checkpoint, resume=False, model_on_meta=False)
    cfg.pretrained = None  # the checkpoint's weights replace any pretrained ones
    model = build_checked(checkpoint, cfg, state["model"], model).to(device)
    return for_inference(model, device), cfg


def check_resumable(path: str | Path, state_cfg: TrainConfig, cfg: TrainConfig, run_world: int = 1,
                    world: int = 1) -> None:
    """Refuse to resume a run with options that would change what it trains, or with another
    number of processes than ``run_world``, the run's (the data each process draws and its
    drop-path seeds depend on it; a checkpoint without the number is of one process)."""
    if run_world != world:
        raise CheckpointError([f"{path}: the run trained in {run_world} process(es), this resume has {world}: "
                               "each process's data and drop-path draws would change; resume it with "
                               f"{run_world} (torchrun --nproc-per-node, ul14 experiment --gpus-per-cell), "
                               "or --overwrite to start a new run"])
    changed = resume_differences(state_cfg, cfg)
    if changed:
        raise CheckpointError([f"{path}: --resume with other options than the run's: {'; '.join(changed)}; "
                               "give the run's options, or --overwrite to start a new run"])


def restore_training_state(path: str | Path, state: dict[str, Any], opt: torch.optim.Optimizer,
                           sched: torch.optim.lr_scheduler.LRScheduler,
                           scaler: torch.amp.GradScaler | None) -> None:
    """Optimiser, scheduler and AMP scaler from a checked checkpoint; CheckpointError naming the
    file if they do not fit (a hand-edited or damaged file)."""
    try:
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        if scaler is not None and state.get("scaler"):
            scaler.load_state_dict(state["scaler"])
    except (ValueError, KeyError, TypeError, RuntimeError, IndexError) as exc:
        raise CheckpointError([f"{path}: its optimiser or scheduler state does not fit the model "
                               f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"]) from None
