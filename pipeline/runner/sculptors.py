"""The sculptor registry: who sculpts a trial, by ``TrialConfig.source``.

A sculptor is called as ``sculptor(cfg, writer, timings, on_step=None) -> None``: it writes the trial's
steps and final/ through ``writer`` (pipeline.trial.TrialWriter), timing its stages in ``timings``
(steps.Timings), and raises stages.TrialFailed when it cannot go on; run_trial records the outcome.
The built-in sculptors are registered here with lazy imports (as pipeline.llm.BACKENDS does), so the
registry is complete wherever it is imported (TrialConfig.validate reads its names) and importing it
loads no sculptor. Another sculptor registers itself with ``@register_sculptor(name, SculptorTraits(...))``
(or plain ``@SCULPTORS.register(name)``, which gives it the default traits).

A sculptor's traits say what the rest of the runner needs to know about it, in one place: the
TrialConfig fields only it reads (a batch resets them for the other sculptors' trials, and a
stored trial of another sculptor that differs only in them is the same trial), whether it talks to
an LLM (then the LLM is checked before any world runs) and whether it plans from the shape prior
alone (then the prompt is checked against the template library first).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from pipeline.common.registry import Registry

if TYPE_CHECKING:
    from pipeline.trial import TrialWriter

    from .config import TrialConfig
    from .steps import Timings

OnStep = Callable[[int, dict], None]

SCULPTORS: Registry[None] = Registry("sculptor")  # name -> sculptor(cfg, writer, timings, on_step=None)


def _never(cfg: "TrialConfig") -> bool:
    return False


def _no_check(cfg: "TrialConfig") -> None:
    return None


@dataclass(frozen=True)
class SculptorTraits:
    """What the runner needs to know about a sculptor (see the module docstring)."""

    own_fields: tuple[str, ...] = ()  # TrialConfig fields only this sculptor reads
    uses_llm: bool = False  # it asks cfg.llm for plans or sub-goals: preflight the backend first
    plans_from_prior: Callable[["TrialConfig"], bool] = _never  # cfg -> whether it plans from the prior alone
    check: Callable[["TrialConfig"], None] = _no_check  # raises InputError for a bad value of its own fields


def _check_pipeline(cfg: "TrialConfig") -> None:
    """The pipeline's refinement grasps need an action-model checkpoint unless they come from the rule, and
    its presses a press-model checkpoint unless they come from the rule."""
    from pathlib import Path

    from pipeline.common.errors import InputError

    if cfg.max_refine_steps > 0 and cfg.grasps != "rule":
        if not cfg.action_model:
            raise InputError("the pipeline needs an action-model checkpoint for its refinement grasps "
                             "(--action-model PATH from `sculpt train actions`), or --max-refine-steps 0",
                             field="action_model")
        if not Path(cfg.action_model).is_file():
            raise InputError("the action-model checkpoint does not exist", field="action_model",
                             value=cfg.action_model)
    if cfg.max_refine_steps > 0 and cfg.press_source != "rule":
        if not cfg.press_model and cfg.press_source == "model":
            raise InputError(f"press_source '{cfg.press_source}' needs a press-model checkpoint (--press-model PATH "
                             "from `sculpt train actions --set primitive=press`)", field="press_model")
        if cfg.press_model and not Path(cfg.press_model).is_file():
            raise InputError("the press-model checkpoint does not exist", field="press_model", value=cfg.press_model)


def register_sculptor(name: str, traits: SculptorTraits = SculptorTraits()):
    """``@register_sculptor(name, traits)``: register a sculptor with its traits."""
    def deco(fn):
        fn.traits = traits
        return SCULPTORS.register(name)(fn)

    return deco


def traits(source: str) -> SculptorTraits:
    """The traits of the sculptor registered as ``source`` (defaults for one registered without)."""
    return getattr(SCULPTORS.get(source), "traits", SculptorTraits())


def unused_fields(source: str) -> set[str]:
    """TrialConfig fields the ``source`` sculptor never reads: the fields the other sculptors own."""
    return {f for name in SCULPTORS.names() if name != source for f in traits(name).own_fields}


# with an LLM the pipeline plans the prompt itself (or asks the prior later); with the rule it plans from the prior
@register_sculptor("pipeline", SculptorTraits(
    own_fields=("llm", "llm_options", "llm_fallback", "action_model", "grasps", "effect_model", "press_source",
                "press_model", "subgoal_choice", "effect_target",
                "effect_min_gain", "subgoal_volume", "subgoal_actions", "own_presses"), uses_llm=True,
    plans_from_prior=lambda cfg: cfg.llm == "rule", check=_check_pipeline))
def _pipeline(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step: OnStep | None = None) -> None:
    """The paper's method (pipeline_sculptor.sculpt_pipeline)."""
    from .pipeline_sculptor import sculpt_pipeline

    sculpt_pipeline(cfg, writer, timings, on_step=on_step)


@register_sculptor("oracle", SculptorTraits(
    own_fields=("oracle_candidates", "oracle_presses", "oracle_min_gain", "oracle_beam",
                "oracle_surface_weight", "oracle_seam_presses"),
    plans_from_prior=lambda cfg: not cfg.goal_file))  # its 3D goal: the template's, unless a goal file is given
def _oracle(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step: OnStep | None = None) -> None:
    """The oracle, given the explicit 3D goal (oracle.sculpt_oracle)."""
    from .oracle import sculpt_oracle

    sculpt_oracle(cfg, writer, timings, on_step=on_step)
