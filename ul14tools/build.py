"""The builder's former name, kept so that ``from ul14tools.build import build_split`` still works.

The package is ``ul14tools.builder``: pytest, ruff and coverage skip folders named ``build``.
"""
from .builder import BuildOptions, build_split  # noqa: F401
from .builder.runner import BuildResult  # noqa: F401
