"""Commands that run other commands: ``experiment run`` and ``demo``."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import Command, fill_group, param_default


def fill_experiment_run(q) -> None:
    from ..experiment.runner import run_plan

    q.add_argument("plan", type=Path, help="the plan, a TOML file (e.g. experiments/smoke.toml)")
    q.add_argument("--out", required=True, type=Path, help="the run folder (one per plan)")
    q.add_argument("--jobs", type=int, default=param_default(run_plan, "jobs"), help="cells run side by side")
    q.set_defaults(func=run_experiment)


def run_experiment(args) -> int:
    from ..experiment.plan import load_plan
    from ..experiment.runner import run_plan

    plan = load_plan(args.plan)
    results = run_plan(plan, args.out, jobs=args.jobs)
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

    p.description = "Synthetic world -> test split -> trivial predictors -> scores, tables and plots."
    p.add_argument("--out", default="demo-output", help="output folder")
    p.add_argument("--seed", type=int, default=param_default(run_demo, "seed"),
                   help="seed of everything the demo makes: the world, the splits, the random "
                        "predictor and the models' training")
    p.add_argument("--models", action=argparse.BooleanOptionalAction, default=None,
                   help="also train and score FPI and WAMF-FPI briefly (default: when the models "
                        "extra is installed)")
    p.set_defaults(func=run_demo_command)


def run_demo_command(args) -> int:
    from ..demo import run_demo

    run_demo(Path(args.out), seed=args.seed, stream=sys.stdout, models=args.models)
    return 0


COMMANDS = (
    Command("experiment", "run an experiment plan (extra 'models')", fill_experiment),
    Command("demo", "run the end-to-end demo", fill_demo),
)
