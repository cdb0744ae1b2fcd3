"""Commands that run other commands: ``experiment run`` and ``demo``."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..bounds import SEED, WORKERS
from .common import Command, fill_group, param_default, ranged


def _gpu_list(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r}: give GPU numbers separated by commas, e.g. 0,1")
    return names


def _slurm_override(text: str):
    from ..experiment.cluster import parse_override

    try:
        return parse_override(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def fill_experiment_run(q) -> None:
    from ..experiment.cluster import EXECUTORS, SLURM_KEYS
    from ..experiment.runner import run_plan

    q.add_argument("plan", type=Path, help="the plan, a TOML file (e.g. experiments/smoke.toml)")
    q.add_argument("--out", required=True, type=Path, help="the run folder (one per plan)")
    q.add_argument("--jobs", type=ranged(WORKERS),
                   help="cells run side by side (default: 1; with --executor local or slurm, every cell)")
    q.add_argument("--gpus", type=_gpu_list, metavar="0,1,...",
                   help="the GPUs that cells side by side take turns on, numbered as this process sees them (inside "
                        "CUDA_VISIBLE_DEVICES=2,3, 0 is GPU 2): "
                        "each running cell gets its own (round-robin; more jobs than GPUs share them) "
                        "(default: every GPU present; where there is none, the children's environment is left as it is)")
    q.add_argument("--gpus-per-cell", type=ranged(WORKERS), default=param_default(run_plan, "gpus_per_cell"), metavar="K",
                   help="GPUs per cell: above 1, a cell's training runs under 'torchrun --nproc-per-node K' "
                        "(DDP; on a machine without GPUs, K CPU processes over gloo)")
    q.add_argument("--executor", choices=EXECUTORS, default=param_default(run_plan, "executor"),
                   help="process: cells as child processes of this command; slurm: each cell a SLURM job "
                        "through submitit (extra 'cluster'); local: the same through submitit's "
                        "LocalExecutor on this machine")
    q.add_argument("--slurm", type=_slurm_override, action="append", metavar="KEY=VALUE",
                   help="override a key of the plan's [slurm] table, the flag once per key ("
                        + ", ".join(SLURM_KEYS) + "; time in minutes) (default: the plan's)")
    q.add_argument("--show-job-script", action="store_true",
                   help="print the sbatch script submitit would submit for a cell, and stop: nothing is "
                        "written or submitted (default: run the plan)")
    q.set_defaults(func=run_experiment)


def run_experiment(args) -> int:
    from ..experiment.plan import load_plan
    from ..experiment.runner import run_plan

    plan = load_plan(args.plan, check_paths=not args.show_job_script)  # a script for a login node's data
    if args.show_job_script:
        from ..experiment.cluster import check_executor, job_script, resources

        res = resources(plan.slurm, args.slurm or [], args.gpus_per_cell)
        check_executor("local", res)  # only that submitit is installed
        print(job_script(args.out, res, plan.name), end="")
        return 0
    results = run_plan(plan, args.out, jobs=args.jobs, gpus=args.gpus, gpus_per_cell=args.gpus_per_cell,
                       executor=args.executor, slurm=args.slurm or [])
    missing = results["summary"]["missing"]
    print(f"wrote {Path(args.out) / 'results.json'} and {Path(args.out) / 'summary.md'}: "
          f"{len(results['cells']) - len(missing)} of {len(results['cells'])} cells finished")
    return 1 if missing else 0


def fill_experiment(p) -> None:
    fill_group(p, "Run the comparisons of a plan (variants x seeds, one budget).", "experiment_command", "ACTION",
               ("run", "run or resume a plan (see docs/experiments.md)",
                "Train, predict and score every cell (variant x seed) of a plan; finished cells are kept, "
                "an interrupted one resumes.", fill_experiment_run))


def fill_demo(p) -> None:
    from ..demo import run_demo

    p.description = ("Synthetic world -> test split -> the training-free methods (centre, random, NCC, SIFT) and, "
                     "with the models extra, FPI and WAMF-FPI -> scores, tables, board and replay.")
    p.add_argument("--out", default="demo-output", help="output folder")
    p.add_argument("--seed", type=ranged(SEED), default=param_default(run_demo, "seed"),
                   help="seed of everything the demo makes: the world, the splits, the random "
                        "predictor and the models' training")
    p.add_argument("--realism", choices=("ul14", "flat"), default="ul14",
                   help="the synthetic world's imagery (ul14 synth --realism): ul14 (relief, off-nadir "
                        "satellites, facades, a lens) or flat (the demo of versions before the presets) "
                        "(default: ul14)")
    p.add_argument("--models", action=argparse.BooleanOptionalAction, default=None,
                   help="also train and score FPI and WAMF-FPI briefly (default: when the models "
                        "extra is installed)")
    p.set_defaults(func=run_demo_command)


def run_demo_command(args) -> int:
    from dataclasses import replace

    from ..demo import DEMO_SYNTH, run_demo
    from ..synth.tree import REALISM

    run_demo(Path(args.out), seed=args.seed, stream=sys.stdout, models=args.models,
             synth=replace(DEMO_SYNTH, factors=REALISM[args.realism]))
    return 0


COMMANDS = (
    Command("experiment", "run an experiment plan (extra 'models')", fill_experiment),
    Command("demo", "run the end-to-end demo", fill_demo),
)
