"""Experiment plans: one TOML file naming the data, one shared budget, the variants and seeds.

Every variant gets the same budget and the same data: budget keys are refused inside a variant.
The plan is translated into the exact ``ul14`` command lines each cell runs, so a cell's record
says precisely what was done. The format is documented in docs/experiments.md.
"""
from __future__ import annotations

import hashlib
import tomllib
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path

from ..bounds import SEED, Range
from ..constants import SYNTH_PLACE_COUNT, SYNTH_QUERIES, SYNTH_WORLD_PX
from ..errors import ProblemsError
from ..models import AUGMENTATIONS, PRETRAINED_FROM_TIMM  # names only: no torch
from ..models.config import MAX_MILESTONES, MILESTONE, OPTION_RANGES, TrainConfig, range_problems  # no torch
from ..scoring.compare import RESAMPLES
from .cluster import slurm_problems

from ..models.registry import list_models  # names only: no torch

MODELS = tuple(list_models())
#: Budget keys -> the ``ul14 train`` flag; shared by every variant.
BUDGET_FLAGS = {"epochs": "--epochs", "batch_size": "--batch-size", "lr": "--lr",
                "milestones": "--milestones", "sat_size": "--sat-size", "uav_size": "--uav-size",
                "max_steps": "--max-steps", "augment": "--augment"}
#: Variant options -> how each becomes ``ul14 train`` flags.
OPTION_KEYS = ("backbone", "pretrained", "pyramid", "branches", "fusion", "upsample", "hanning",
               "center_r", "negative_weight", "weight_decay", "drop_path", "xcorr_scale", "uav_input")
SYNTH_KEYS = {"seed": int, "places": int, "queries": int, "world_px": int, "realism": str, "factors": list}
SYNTH_RANGES = {"seed": SEED, "places": SYNTH_PLACE_COUNT, "queries": SYNTH_QUERIES, "world_px": SYNTH_WORLD_PX}
#: A variant's name names its cells' folders (``<name>-seed<seed>``) and rows of summary.md.
MAX_NAME = 100
#: The paper's figures beside a variant: RDS x 100 and MA@K in %.
REPORTED = Range(0, 100, integer=False)
DATA_KEYS = ("train", "test", "synth", "train_places", "test_places", "build_seed", "train_format")
PLAN_KEYS = ("name", "description", "baseline", "seeds", "resamples", "reported_source", "data",
             "budget", "variants", "slurm")


class PlanError(ProblemsError):
    what = "invalid experiment plan"


@dataclass(frozen=True)
class Variant:
    name: str
    model: str
    options: dict
    reported: dict = field(default_factory=dict)  # {"rds": x100 figure, "ma": {"5": %...}}

    def train_flags(self, plan_dir: Path) -> list[str]:
        o, flags = self.options, []
        if "backbone" in o:
            flags += ["--backbone", str(o["backbone"])]
        if "pretrained" in o:  # "timm" asks timm for its weights; anything else is a local file
            given = o["pretrained"]
            flags += ["--pretrained", given if given == "timm" else str((plan_dir / given).resolve())]
        if o.get("pyramid", True) is False:
            flags.append("--no-pyramid")
        if "branches" in o:
            flags += ["--branches", ",".join(o["branches"])]
        if o.get("fusion", "learned") == "equal":
            flags.append("--equal-fusion")
        if o.get("upsample", True) is False:
            flags.append("--no-upsample")
        if o.get("hanning", True) is False:
            flags.append("--balance-loss")
        if "center_r" in o:
            flags += ["--center-r", str(o["center_r"])]
        if "negative_weight" in o:
            flags += ["--negative-weight", repr(float(o["negative_weight"]))]
        for key, flag in (("weight_decay", "--weight-decay"), ("drop_path", "--drop-path"),
                          ("xcorr_scale", "--xcorr-scale")):
            if key in o:
                flags += [flag, repr(float(o[key]))]
        if "uav_input" in o:
            flags += ["--uav-input", o["uav_input"]]
        return flags


@dataclass(frozen=True)
class Plan:
    path: Path
    digest: str  # sha256 of the plan file's bytes: a run folder belongs to one plan
    name: str
    description: str
    baseline: str
    seeds: tuple[int, ...]
    resamples: int
    reported_source: str
    data: dict
    budget: dict
    variants: tuple[Variant, ...]
    slurm: dict = field(default_factory=dict)  # job resources for --executor slurm (cluster.SLURM_KEYS)

    def budget_flags(self) -> list[str]:
        flags = []
        for key, flag in BUDGET_FLAGS.items():
            if key not in self.budget:
                continue
            value = self.budget[key]
            if isinstance(value, list):
                value = ",".join(str(v) for v in value)
            flags += [flag, str(value)]
        return flags

    def as_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "file": str(self.path),
                "sha256": self.digest, "baseline": self.baseline, "seeds": list(self.seeds),
                "resamples": self.resamples, "reported_source": self.reported_source,
                "data": self.data, "budget": self.budget,
                "variants": [{"name": v.name, "model": v.model, "options": v.options,
                              "reported": v.reported} for v in self.variants],
                **({"slurm": self.slurm} if self.slurm else {})}


def _check_keys(table: dict, allowed, where: str, problems: list[str]) -> None:
    for key in table:
        if key not in allowed:
            problems.append(f"{where}: unknown key {key!r} (allowed: {', '.join(allowed)})")


def _check_type(value, kinds, where: str, problems: list[str]) -> bool:
    if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
        names = " or ".join(k.__name__ for k in kinds)
        problems.append(f"{where}: expected {names}, got {value!r}")
        return False
    return True


def _name_problem(name) -> str | None:
    """Why ``name`` cannot name a variant; None if it can."""
    if not isinstance(name, str) or not name.strip() or len(name) > MAX_NAME or "/" in name:
        return f"must be a non-empty string of at most {MAX_NAME} characters without '/', got {name!r}"
    if any(unicodedata.category(c) in ("Cc", "Zl", "Zp") for c in name):
        return f"holds a control character or line break, got {name!r}"
    return None


def _number_problems(table: dict, ranges: dict, where: str, problems: list[str]) -> None:
    """A problem for every value of ``table`` outside its range (NaN and infinities too)."""
    for key, bound in ranges.items():
        if key in table and (problem := bound.problem(table[key])) is not None:
            problems.append(f"{where}.{key}: {problem}, got {table[key]!r}")


def _reported_problems(reported: dict, where: str, problems: list[str]) -> None:
    _number_problems(reported, {"rds": REPORTED}, where, problems)
    ma = reported.get("ma", {})
    if not isinstance(ma, dict):
        problems.append(f"{where}.ma: expected a table of MA@K figures, got {ma!r}")
        return
    _number_problems(ma, dict.fromkeys(ma, REPORTED), f"{where}.ma", problems)


def _train_range_problems(budget: dict, options: dict, where: str, problems: list[str]) -> None:
    """The ranges of ``ul14 train`` itself (models.config.range_problems) on the budget merged
    with a variant's options, so that no cell fails on a value its plan allowed; problems of the
    budget's own keys are left to the budget's check, which names them once."""
    merged = {"sat_size": TrainConfig.__dataclass_fields__["sat_size"].default, **budget,
              **{key: options[key] for key in OPTION_KEYS if key in options and key in OPTION_RANGES}}
    if "xcorr_scale" in options:
        merged["model_options"] = {"xcorr_scale": options["xcorr_scale"]}
    for key, value, problem in range_problems(merged):
        if key not in BUDGET_FLAGS:
            problems.append(f"{where}.{key}: {problem}, got {value!r}")


def _variant(raw, k: int, path: Path, budget: dict, problems: list[str], check_paths: bool) -> Variant | None:
    where = f"{path}: variants[{k}]"
    start = len(problems)
    if not isinstance(raw, dict):
        problems.append(f"{where}: expected a table ([[variants]])")
        return None
    for key in raw:
        if key in BUDGET_FLAGS:
            problems.append(f"{where}: sets {key!r}, which belongs to [budget]: every variant "
                            "gets the same budget")
    _check_keys({k_: v for k_, v in raw.items() if k_ not in BUDGET_FLAGS},
                ("name", "model", "options", "reported"), where, problems)
    name, model = raw.get("name"), raw.get("model")
    if (name_problem := _name_problem(name)) is not None:
        problems.append(f"{where}: name {name_problem}")
    if model not in MODELS:
        problems.append(f"{where}: model must be one of {', '.join(MODELS)}, got {model!r}")
    options = raw.get("options", {})
    if not isinstance(options, dict):
        problems.append(f"{where}.options: expected a table")
        options = {}
    for key in options:
        if key in BUDGET_FLAGS:
            problems.append(f"{where}.options: sets {key!r}, which belongs to [budget]: every "
                            "variant gets the same budget")
    _check_keys({k_: v for k_, v in options.items() if k_ not in BUDGET_FLAGS}, OPTION_KEYS,
                f"{where}.options", problems)
    for key, kinds in (("backbone", (str,)), ("pretrained", (str,)), ("pyramid", (bool,)),
                       ("upsample", (bool,)), ("hanning", (bool,)), ("branches", (list,))):
        if key in options:
            _check_type(options[key], kinds, f"{where}.options.{key}", problems)
    _train_range_problems(budget, options, f"{where}.options", problems)
    if isinstance(options.get("pretrained"), str) and options["pretrained"] != PRETRAINED_FROM_TIMM \
            and check_paths and not (path.parent / options["pretrained"]).is_file():
        problems.append(f"{where}.options.pretrained: {options['pretrained']!r}: no such weights file "
                        f"({(path.parent / options['pretrained']).resolve()})")
    if "uav_input" in options and options["uav_input"] not in ("square", "squash"):
        problems.append(f"{where}.options.uav_input: 'square' or 'squash', got {options['uav_input']!r}")
    if "fusion" in options and options["fusion"] not in ("learned", "equal"):
        problems.append(f"{where}.options.fusion: 'learned' or 'equal', got {options['fusion']!r}")
    if isinstance(options.get("branches"), list) and (
            not options["branches"] or not set(options["branches"]) <= {"A1", "A2", "A3"}):
        problems.append(f"{where}.options.branches: a non-empty subset of A1, A2, A3")
    if model == "fpi" and set(options) & {"pyramid", "branches", "fusion", "upsample"}:
        problems.append(f"{where}.options: pyramid, branches, fusion and upsample are WAMF-FPI "
                        "ablations; FPI has none of them")
    reported = raw.get("reported", {})
    if not isinstance(reported, dict):
        problems.append(f"{where}.reported: expected a table")
        reported = {}
    _reported_problems(reported, f"{where}.reported", problems)
    if len(problems) > start:
        return None
    return Variant(name.strip(), model, dict(options), dict(reported))


def _data(raw, path: Path, problems: list[str], check_paths: bool) -> dict:
    where = f"{path}: [data]"
    if not isinstance(raw, dict):
        problems.append(f"{where}: missing or not a table")
        return {}
    _check_keys(raw, DATA_KEYS, where, problems)
    given = "train" in raw or "test" in raw
    if given == ("synth" in raw):
        problems.append(f"{where}: give either train and test (built splits) or synth (a "
                        "synthetic world the runner builds)")
        return {}
    data = dict(raw)
    if given:
        for key in ("train", "test"):
            if not isinstance(raw.get(key), str):
                problems.append(f"{where}: {key} must be the path of a split")
                continue
            split = (path.parent / raw[key]).resolve()
            if check_paths and not split.is_dir():
                problems.append(f"{where}: {key} = {raw[key]!r}: no such folder ({split})")
            data[key] = str(split)
        return data
    synth = raw["synth"]
    if not isinstance(synth, dict):
        problems.append(f"{where}.synth: expected a table")
        return {}
    _check_keys(synth, tuple(SYNTH_KEYS), f"{where}.synth", problems)
    _number_problems(synth, SYNTH_RANGES, f"{where}.synth", problems)
    if "build_seed" in raw:
        _number_problems(raw, {"build_seed": SEED}, where, problems)
    if "seed" not in synth:
        problems.append(f"{where}.synth: seed is required")
    _realism_problems(synth, f"{where}.synth", problems)
    for key in ("train_places", "test_places"):
        places = raw.get(key)
        if not isinstance(places, list) or not places or not all(isinstance(p, str) for p in places):
            problems.append(f"{where}: {key} must be a non-empty list of place names")
    if isinstance(raw.get("train_places"), list) and isinstance(raw.get("test_places"), list):
        shared = sorted(set(raw["train_places"]) & set(raw["test_places"]))
        if shared:
            problems.append(f"{where}: train and test share place(s) {', '.join(shared)}")
    return data


def _realism_problems(synth: dict, where: str, problems: list[str]) -> None:
    """``realism`` (a preset of ``ul14 synth --realism``) or ``factors`` (a list, as --factors)."""
    from ..synth.tree import REALISM, check_factors

    if "realism" in synth and "factors" in synth:
        problems.append(f"{where}: give realism (a preset) or factors (one by one), not both")
    if "realism" in synth and synth["realism"] not in REALISM:
        problems.append(f"{where}.realism: {synth['realism']!r} is not a preset ({', '.join(REALISM)})")
    if "factors" in synth:
        factors = synth["factors"]
        if not isinstance(factors, list) or not all(isinstance(f, str) for f in factors):
            problems.append(f"{where}.factors: expected a list of factor names")
            return
        try:
            check_factors(factors)
        except ValueError as exc:
            problems.append(f"{where}.factors: {exc}")


def load_plan(path: str | Path, check_paths: bool = True) -> Plan:
    """Read and check a plan; raise :class:`PlanError` listing every problem. Paths in the plan
    are relative to its own folder; ``check_paths=False`` checks the plan without its data."""
    path = Path(path)
    try:
        body = path.read_bytes()
        raw = tomllib.loads(body.decode("utf-8"))
    except OSError as exc:
        raise PlanError([f"{path}: unreadable: {exc}"]) from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise PlanError([f"{path}: not valid TOML: {exc}"]) from None
    except RecursionError:  # tomllib recurses once per level of nesting
        raise PlanError([f"{path}: not valid TOML: nested too deeply"]) from None
    problems: list[str] = []
    _check_keys(raw, PLAN_KEYS, str(path), problems)
    budget = raw.get("budget", {})
    if not isinstance(budget, dict):
        problems.append(f"{path}: [budget]: expected a table")
        budget = {}
    _check_keys(budget, tuple(BUDGET_FLAGS), f"{path}: [budget]", problems)
    # the ranges of ul14 train itself: a NaN learning rate would fail the runner at its JSON
    problems += [f"{path}: [budget].{key}: {problem}, got {value!r}"
                 for key, value, problem in range_problems({k: v for k, v in budget.items() if k in BUDGET_FLAGS})
                 if key != "milestones"]
    milestones = budget.get("milestones", [1])  # ul14 train refuses an empty list (--milestones "")
    if not isinstance(milestones, list) or not 1 <= len(milestones) <= MAX_MILESTONES \
            or any(MILESTONE.problem(m) is not None for m in milestones):
        problems.append(f"{path}: [budget].milestones: must be a list of epochs (1 to {MAX_MILESTONES} of them), "
                        f"each {MILESTONE.phrase()}, got {milestones!r}")
    augment = budget.get("augment", [])
    if not isinstance(augment, list) or not all(a in AUGMENTATIONS for a in augment):
        problems.append(f"{path}: [budget].augment: must be a list of augmentation names "
                        f"({', '.join(AUGMENTATIONS)}), got {augment!r}")
    data = _data(raw.get("data"), path, problems, check_paths)
    variants = []
    raw_variants = raw.get("variants")
    if not isinstance(raw_variants, list) or len(raw_variants) < 1:
        problems.append(f"{path}: no [[variants]]")
        raw_variants = []
    for k, rv in enumerate(raw_variants):
        v = _variant(rv, k, path, budget, problems, check_paths)
        if v is not None:
            variants.append(v)
    names = [v.name for v in variants]
    for name in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"{path}: variant name {name!r} is used twice")
    seeds = raw.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or any(SEED.problem(s) is not None for s in seeds) \
            or len(set(seeds)) != len(seeds):
        problems.append(f"{path}: seeds must be a non-empty list of distinct integers, each {SEED.phrase()}, "
                        f"got {seeds!r}")
        seeds = [0]
    baseline = raw.get("baseline", names[0] if names else "")
    if names and baseline not in names:
        problems.append(f"{path}: baseline {baseline!r} is not a variant ({', '.join(names)})")
    resamples = raw.get("resamples", 10_000)
    if (problem := RESAMPLES.problem(resamples)) is not None:
        problems.append(f"{path}: resamples {problem}, got {resamples!r}")
    plan_name = raw.get("name", "")
    if not isinstance(plan_name, str) or any(unicodedata.category(c) in ("Cc", "Zl", "Zp") for c in plan_name):
        problems.append(f"{path}: name must be text without control characters or line breaks, got {plan_name!r}")
    if "slurm" in raw:
        problems += slurm_problems(raw["slurm"], f"{path}: [slurm]")
    if problems:
        raise PlanError(problems)
    return Plan(path=path.resolve(), digest="sha256:" + hashlib.sha256(body).hexdigest(),
                name=str(raw.get("name", path.stem)), description=str(raw.get("description", "")),
                baseline=baseline, seeds=tuple(seeds), resamples=resamples,
                reported_source=str(raw.get("reported_source", "")), data=data, budget=dict(budget),
                variants=tuple(variants), slurm=dict(raw.get("slurm", {})))
