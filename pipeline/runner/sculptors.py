"""The sculptor registry: who sculpts a trial, by ``TrialConfig.source``.

A sculptor is called as ``sculptor(cfg, writer, timings, on_step=None) -> None``: it writes the trial's
steps and final/ through ``writer`` (pipeline.trial.TrialWriter), timing its stages in ``timings``
(steps.Timings), and raises stages.TrialFailed when it cannot go on; run_trial records the outcome.
The built-in sculptors are registered here with lazy imports (as pipeline.llm.BACKENDS does), so the
registry is complete wherever it is imported (TrialConfig.validate reads its names) and importing it
loads no sculptor. Another sculptor registers itself with ``@SCULPTORS.register(name)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

from pipeline.common.registry import Registry

if TYPE_CHECKING:
    from pipeline.trial import TrialWriter

    from .config import TrialConfig
    from .steps import Timings

OnStep = Callable[[int, dict], None]

SCULPTORS: Registry[None] = Registry("sculptor")  # name -> sculptor(cfg, writer, timings, on_step=None)


@SCULPTORS.register("pipeline")
def _pipeline(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step: OnStep | None = None) -> None:
    """The paper's method (pipeline_sculptor.sculpt_pipeline)."""
    from .pipeline_sculptor import sculpt_pipeline

    sculpt_pipeline(cfg, writer, timings, on_step=on_step)


@SCULPTORS.register("oracle")
def _oracle(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step: OnStep | None = None) -> None:
    """The oracle, given the explicit 3D goal (oracle.sculpt_oracle)."""
    from .oracle import sculpt_oracle

    sculpt_oracle(cfg, writer, timings, on_step=on_step)
