"""Reference models: inference latency per pair on this machine, and size beside Table 2.

Run: .venv/bin/python benchmarks/bench_models.py [--repeats 5] [--batch 1] [--allocator keep|default]
     [--out-md F]

Both models are timed in the same process, alternately, at the paper's input sizes (satellite
400 x 400, UAV 128 x 128), after warm-up runs, with torch.no_grad(); the figure is the median
seconds per (UAV, satellite) pair, for each model as built (NCHW weights) and as ``ul14 predict
--checkpoint`` runs it (``for_inference``: channels-last weights on the CPU), in a process whose
allocator is set as that command sets it (``--allocator keep``, the default) or left as glibc
ships it (``--allocator default``). On a GPU (when present) the same is done with CUDA
synchronisation, plus training steps per second at batch 16 with mixed precision.
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import time

import torch

from ul14tools.models import REFERENCE_MODELS, create_model
from ul14tools.models.allocator import keep_freed_memory
from ul14tools.models.infer import for_inference
from ul14tools.models.losses import batch_targets, weighted_bce
from ul14tools.models.summary import summarize_model, to_markdown


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def latency(model, device, batch: int, repeats: int, warmup: int = 2) -> list[float]:
    uav = torch.randn(batch, 3, model.uav_size, model.uav_size, device=device)
    sat = torch.randn(batch, 3, model.sat_size, model.sat_size, device=device)
    times = []
    with torch.no_grad():
        for i in range(warmup + repeats):
            _sync(device)
            t = time.perf_counter()
            model(uav, sat)
            _sync(device)
            if i >= warmup:
                times.append((time.perf_counter() - t) / batch)
    return times


def train_steps_per_s(model, device, batch: int = 16, steps: int = 10) -> float:
    opt = torch.optim.AdamW(model.parameters(), lr=4e-4)
    scaler = torch.amp.GradScaler("cuda")
    uav = torch.randn(batch, 3, model.uav_size, model.uav_size, device=device)
    sat = torch.randn(batch, 3, model.sat_size, model.sat_size, device=device)
    model.train()
    for i in range(steps + 2):
        if i == 2:
            _sync(device)
            start = time.perf_counter()
        with torch.autocast("cuda"):
            out = model(uav, sat)
        size = out.shape[-1]
        target, weight = batch_targets(size, size, [size // 2] * batch, [size // 3] * batch,
                                       33 if size == 400 else 1, 15.0, True, device=device)
        loss = weighted_bce(out, target, weight)
        opt.zero_grad()
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
    _sync(device)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--out-md", help="also write the Markdown block here")
    parser.add_argument("--allocator", choices=("keep", "default"), default="keep",
                        help="keep: glibc keeps freed memory, as `ul14 predict --checkpoint` sets it "
                             "(models/allocator.py); default: glibc as it comes")
    args = parser.parse_args()
    kept = keep_freed_memory() if args.allocator == "keep" else False
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    torch.manual_seed(0)
    lines = [f"Date {datetime.date.today()}; {platform.machine()}, os.cpu_count() = {os.cpu_count()}, "
             f"torch {torch.__version__} ({torch.get_num_threads()} CPU threads); batch {args.batch}, "
             f"{args.repeats} timed runs after 2 warm-up runs, median seconds per pair; allocator: "
             f"{'glibc keeps freed memory (keep_freed_memory)' if kept else 'as it comes'}.", ""]
    for device in devices:
        # as built (NCHW weights), and as `ul14 predict --checkpoint` runs them (for_inference:
        # channels-last weights on the CPU; on a GPU the same as built)
        layouts = ("as built", "for_inference") if device.type == "cpu" else ("as built",)
        models = {}
        for name in REFERENCE_MODELS:
            torch.manual_seed(0)
            base = create_model(name).to(device).eval()
            models[(name, "as built")] = base
            if "for_inference" in layouts:
                torch.manual_seed(0)
                models[(name, "for_inference")] = for_inference(create_model(name).to(device), device)
        runs = {key: [] for key in models}
        for _ in range(args.repeats):  # alternate, so that drifts of the machine hit all alike
            for key, model in models.items():
                runs[key] += latency(model, device, args.batch, 1, warmup=0 if runs[key] else 2)
        med = {key: statistics.median(t) for key, t in runs.items()}
        name = torch.cuda.get_device_name(0) if device.type == "cuda" else (platform.processor() or "CPU")
        lines += [f"### Latency on {device.type} ({name})", "", "| model | layout | s / pair (median) | min | max |",
                  "|---|---|---|---|---|"]
        lines += [f"| {m} | {lay} | {med[(m, lay)]:.3f} | {min(t):.3f} | {max(t):.3f} |" for (m, lay), t in runs.items()]
        lines.append("")
        baseline, proposed = REFERENCE_MODELS
        for lay in layouts:
            ratio = med[(proposed, lay)] / med[(baseline, lay)]
            lines.append(f"- WAMF-FPI / FPI latency, {lay}: **{ratio:.2f} x** (paper: 1.69 x)")
        lines.append("")
        if device.type == "cuda":
            lines += ["| model | training steps / s (batch 16, AMP) |", "|---|---|"]
            lines += [f"| {m} | {train_steps_per_s(create_model(m).to(device), device):.2f} |" for m in REFERENCE_MODELS]
            lines.append("")
    lines += ["### Size beside Table 2", "", to_markdown([summarize_model(m) for m in REFERENCE_MODELS])]
    text = "\n".join(lines)
    print(text)
    if args.out_md:
        with open(args.out_md, "w", encoding="utf-8") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
