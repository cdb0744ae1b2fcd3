"""Models by name, in the manner of timm: :func:`register_model`, :func:`create_model`,
:func:`list_models`.

Importing this module imports no torch, so that the command line can list the models without
loading it. A model is registered under a name either by a ``"package.module:attribute"``
string, imported on first use (FPI and WAMF-FPI register themselves so, in
``ul14tools/models/__init__.py``), or with the decorator:

    from ul14tools.models import create_model, register_model

    @register_model("my-fpi", default_backbone="resnet18")
    class MyFPI(torch.nn.Module):
        ...

    model = create_model("my-fpi", sat_size=400)

What a model must offer to be trained and run by ``ul14 train`` / ``ul14 predict`` is listed in
docs/models.md ("Adding a model").
"""
from __future__ import annotations

import fnmatch
import importlib
import inspect
from dataclasses import dataclass
from typing import Any, Callable, Iterable, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


@dataclass(frozen=True)
class ModelInfo:
    """A registered model and the facts about it that the rest of the toolkit needs without
    building it.

    ``default_backbone``: the timm backbone it uses unless told otherwise (None: no backbone
    option). ``xcorr_scale``: its default correlation scale, which a run's config records (None:
    none). ``center_r``: the side of its loss's positive square at a 400-pixel map (the model's
    ``center_r`` attribute, scaled to the map by the trainer). ``weight_markers``: ``fnmatch``
    patterns of weight names only this model has, used to say which model a checkpoint's
    weights look like."""

    name: str
    target: str | Callable[..., Any]
    default_backbone: str | None = None
    xcorr_scale: float | None = None
    center_r: int | None = None
    weight_markers: tuple[str, ...] = ()
    description: str = ""


_REGISTRY: dict[str, ModelInfo] = {}


def _target_name(target: str | Callable[..., Any]) -> str:
    if isinstance(target, str):
        return target
    return f"{target.__module__}:{target.__qualname__}"


def _add(info: ModelInfo) -> None:
    old = _REGISTRY.get(info.name)
    if old is not None and _target_name(old.target) != _target_name(info.target):
        raise ValueError(f"model {info.name!r} is registered already (as {_target_name(old.target)}); "
                         "choose another name")
    _REGISTRY[info.name] = info


def register_model(name: str, target: str | None = None, *, default_backbone: str | None = None,
                   xcorr_scale: float | None = None, center_r: int | None = None,
                   weight_markers: Iterable[str] = (), description: str = "") -> Callable[[F], F] | None:
    """Register a model constructor under ``name``.

    With ``target`` (``"package.module:attribute"``) the model is registered now and imported
    when first built; without it, the call returns a decorator for the class or function that
    builds the model. Registering one name twice for different targets is refused."""
    if not name or not isinstance(name, str):
        raise ValueError(f"a model name must be a non-empty string, got {name!r}")
    facts = dict(default_backbone=default_backbone, xcorr_scale=xcorr_scale, center_r=center_r,
                 weight_markers=tuple(weight_markers), description=description)
    if target is not None:
        if not isinstance(target, str) or target.count(":") != 1:
            raise ValueError(f"model {name!r}: the target must read 'package.module:attribute', got {target!r}")
        _add(ModelInfo(name, target, **facts))
        return None

    def decorate(constructor: F) -> F:
        _add(ModelInfo(name, constructor, **facts))
        return constructor

    return decorate


def list_models(pattern: str = "*") -> list[str]:
    """The registered names matching the ``fnmatch`` pattern, sorted."""
    return sorted(n for n in _REGISTRY if fnmatch.fnmatchcase(n, pattern))


def is_model(name: str) -> bool:
    """Whether a model is registered as ``name``."""
    return isinstance(name, str) and name in _REGISTRY


def model_info(name: str) -> ModelInfo:
    """The registration of ``name``; ValueError naming the registered models if there is none."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown model {name!r}; choose from {', '.join(list_models())}") from None


def model_entrypoint(name: str) -> Callable[..., Any]:
    """The class or function that builds ``name`` (its module is imported here, with torch)."""
    target = model_info(name).target
    if not isinstance(target, str):
        return target
    module, attribute = target.split(":")
    return getattr(importlib.import_module(module), attribute)


def model_options(name: str) -> tuple[str, ...] | None:
    """The keyword options ``create_model(name, ...)`` takes; None if it takes any (``**kwargs``)."""
    parameters = inspect.signature(model_entrypoint(name)).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return tuple(p.name for p in parameters
                 if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY))


def option_problem(name: str, options: Iterable[str]) -> str | None:
    """Which of ``options`` model ``name`` does not take, in words; None if it takes them all."""
    known = model_options(name)
    if known is None:
        return None
    unknown = [o for o in options if o not in known]
    if not unknown:
        return None
    return (f"model {name!r} has no option {', '.join(map(repr, unknown))} "
            f"(its options: {', '.join(known)})")


def create_model(name: str, **options: Any) -> Any:
    """The model registered as ``name``, built with ``options`` (its keyword arguments, plain
    data); ValueError for an unknown name or an option it does not take."""
    problem = option_problem(name, options)
    if problem is not None:
        raise ValueError(problem)
    return model_entrypoint(name)(**options)


def guess_model(weight_names: Iterable[str]) -> str | None:
    """The first registered model that some weight name marks as its own (``weight_markers``)."""
    names = list(weight_names)
    for info in _REGISTRY.values():
        if any(fnmatch.fnmatchcase(k, pattern) for pattern in info.weight_markers for k in names):
            return info.name
    return None
