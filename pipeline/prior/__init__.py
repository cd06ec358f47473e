"""Text-to-shape priors (the paper's Point-E step): prompt -> dense cloud and 5 x 5 x 5 occupancy.

``make_prior(name, **options)`` from a registry: 'templates' (the built-in parametric library, the
offline default) and 'point_e' (the real Point-E model, when the package and its weights are present).
``shape_prior(prompt, name="templates")`` memoises results per process and always returns the
prior's best guess; ``check_prompt`` is the gate that refuses a prompt the prior has no good match for.
"""

from __future__ import annotations

from functools import lru_cache

from pipeline.common.registry import Registry

from .base import PriorResult, fit_to_grid, voxelize

PRIORS: Registry = Registry("shape prior")


@PRIORS.register("templates")
def _templates(**options):
    from .templates import TemplatePrior
    return TemplatePrior(**options)


@PRIORS.register("point_e")
def _point_e(**options):
    from .point_e_prior import PointEPrior
    return PointEPrior(**options)


@lru_cache(maxsize=16)
def _cached_prior(name: str, options: tuple):
    return PRIORS.create(name, **dict(options))


def make_prior(name: str = "templates", **options):
    """A prior by name: a callable ``prior(prompt, seed=0) -> PriorResult``."""
    return _cached_prior(name, tuple(sorted(options.items())))


@lru_cache(maxsize=64)
def _cached_result(prompt: str, name: str, seed: int) -> PriorResult:
    return make_prior(name)(prompt, seed=seed)


def shape_prior(prompt: str, name: str = "templates", seed: int = 0) -> PriorResult:
    """The prior's result for ``prompt`` (memoised per process; treat the arrays as read-only)."""
    return _cached_result(prompt, name, int(seed))


def check_prompt(prompt: str, name: str = "templates", nearest: bool = False) -> dict | None:
    """How prior ``name`` accepts ``prompt`` (pipeline.prior.templates.TemplatePrior.check), or None for a
    prior that makes a shape for any prompt (Point-E). Raises NoTemplateMatch (an InputError) when the
    template library has no good match and ``nearest`` is False."""
    prior = make_prior(name)
    check = getattr(prior, "check", None)
    return check(prompt, nearest=bool(nearest)) if callable(check) else None


__all__ = ["check_prompt", "PRIORS", "PriorResult", "make_prior", "shape_prior", "voxelize", "fit_to_grid"]
