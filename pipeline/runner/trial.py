"""One full trial (the paper's Methodology) written step by step into a trial directory.

run_trial opens (or resumes) the trial directory and hands it to the sculptor that ``cfg.source`` names
in the sculptor registry (sculptors.SCULPTORS: 'pipeline', the paper's method in pipeline_sculptor, or
'oracle', the explicit-goal sculptor in oracle), then records how the trial ended. ``resume=True`` on a
replayable world (the simulator) re-executes the finished steps' recorded actions on a fresh world (it is
deterministic for its seed, and every random stream is consumed in the same order), then goes on exactly
where the trial stopped; on a world that cannot be replayed (a robot) it goes on from the world as it
stands and the last step's recorded capture (stages.coarse_stage).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable

from pipeline.common.config import to_dict
from pipeline.common.errors import InputError
from pipeline.common.io import read_json
from pipeline.llm.guard import BackendUnavailable
from pipeline.trial import TrialWriter, layout

from .config import TrialConfig
from .sculptors import SCULPTORS, traits
from .stages import Decision, TrialFailed, coarse_stage, make_world, refine_stage  # noqa: F401
from .steps import Timings

# Decision, coarse_stage, make_world and refine_stage live in stages; they stay importable from here,
# their former home, for code outside this repository


def shape_name(prompt: str) -> str:
    """The shape word(s) of a prompt, used in CLIP templates: 'a tall line' -> 'tall line', 'X' -> 'X'."""
    text = prompt.strip().rstrip(".")
    return re.sub(r"^(an?|the)\s+", "", text, flags=re.I) or text


def _open_writer(cfg: TrialConfig, out: Path, resume: bool) -> TrialWriter:
    if resume:
        writer = TrialWriter.resume(out)
        stored = writer.meta().get("config", {})
        diff = cfg.differences(stored) if stored else []
        if diff:
            raise InputError(f"resume with a different config (fields {', '.join(diff)}); "
                             "resume takes the trial's own config", file=str(out / layout.TRIAL_JSON))
        return writer
    return TrialWriter.create(out, prompt=cfg.prompt, seed=cfg.seed, config=to_dict(cfg), source=cfg.source,
                              shape=shape_name(cfg.prompt),
                              backends={"world": "sim", "llm": cfg.llm, "prior": cfg.prior,
                                        "action_model": cfg.action_model or ""})


def config_of_trial(out: str | Path) -> TrialConfig:
    """The TrialConfig stored in a trial's trial.json (what `sculpt run --resume` continues with)."""
    from pipeline.common.config import from_dict

    meta = read_json(Path(out) / layout.TRIAL_JSON)
    return from_dict(TrialConfig, meta.get("config", {}), source=str(Path(out) / layout.TRIAL_JSON))


def run_trial(cfg: TrialConfig, out: str | Path, *, resume: bool = False,
              on_step: Callable[[int, dict], None] | None = None) -> dict:
    """Run (or resume) one trial into ``out``; returns trial.json's final contents.

    A trial whose reasoner fails every retry or whose simulation diverges ends with status 'failed'
    and its reason; every step written so far stays intact. A second process on the same folder
    raises pipeline.trial.lock.TrialBusy and writes nothing.
    """
    from pipeline.trial.lock import trial_lock

    cfg.validate()
    out = Path(out)
    if resume and (out / layout.TRIAL_JSON).is_file() and read_json(out / layout.TRIAL_JSON).get("status") == "done":
        return read_json(out / layout.TRIAL_JSON)  # nothing left to do; a finished trial is never rewritten
    if traits(cfg.source).uses_llm:  # no key, no server, no model file: exit 2 before any world runs
        from pipeline.llm import preflight

        preflight(cfg.llm, **cfg.llm_options)
    if needs_template(cfg):
        from pipeline.prior import check_prompt

        check_prompt(cfg.prompt, cfg.prior, cfg.nearest)  # a prompt the library has no shape for: exit 2 here
    with trial_lock(out):  # one writer per trial folder (TrialBusy for a second one)
        return _run_locked(cfg, out, resume, on_step)


def needs_template(cfg: TrialConfig) -> bool:
    """Whether the trial plans from the shape prior alone (its sculptor's traits say when: the oracle
    without a goal file of its own, the pipeline with the rule-based reasoner)."""
    return bool(traits(cfg.source).plans_from_prior(cfg))


def _run_locked(cfg: TrialConfig, out: Path, resume: bool, on_step) -> dict:
    sculpt = SCULPTORS.get(cfg.source)  # looked up per trial: a sculptor registered later is found
    writer = _open_writer(cfg, out, resume)
    timings = Timings(dict(writer.meta().get("timings") or {}) if resume else {})
    try:
        sculpt(cfg, writer, timings, on_step=on_step)
    except (TrialFailed, BackendUnavailable) as e:  # recorded, steps kept; resume once the backend answers
        writer.event("error", reason=str(e))
        writer.set_status("failed", reason=str(e), timings=timings.seconds)
        return writer.meta()
    except Exception as e:  # a diverged simulation or a bug: record it, keep the steps
        from pipeline.world.mpm import SimulationDiverged

        reason = f"{type(e).__name__}: {e}"
        writer.event("error", reason=reason)
        writer.set_status("failed", reason=reason, timings=timings.seconds)
        if isinstance(e, (SimulationDiverged, InputError)):
            return writer.meta()
        raise
    writer.set_status("done", timings=timings.seconds)
    return writer.meta()
