"""The configuration of one trial: everything that decides its outcome, written into trial.json."""

from __future__ import annotations

from dataclasses import dataclass, field

GRASP_SOURCES = ("model", "rule", "model_or_rule")  # TrialConfig.grasps
PRESS_SOURCES = ("rule", "model", "model_and_rule")  # TrialConfig.press_source
SUBGOAL_CHOICES = ("first", "best")  # TrialConfig.subgoal_choice
EFFECT_TARGETS = ("surface", "solid")  # TrialConfig.effect_target


@dataclass
class TrialConfig:
    """One sculpting trial. Defaults are the offline set-up: rule-based reasoner, template prior."""

    prompt: str = ""  # the text goal, e.g. 'X' or 'a tall line'
    seed: int = 0  # fixes every random choice (world sampling, camera noise, perception, models)
    preset: str = "ci"  # clay-world preset: ci, default or fine
    world: dict = field(default_factory=dict)  # dotted overrides of the preset, e.g. {"placement_error": 0.002}
    world_backend: str = "sim"  # the clay world by registry name (pipeline.world.WORLDS): sim, or a robot's
    # the sculptor by registry name (pipeline.runner.sculptors.SCULPTORS): 'pipeline' (the paper's method) or
    # 'oracle' (explicit 3D goal)
    source: str = "pipeline"
    llm: str = "rule"  # LLM backend (pipeline.llm registry): rule, openai, gemini, gguf, replay
    llm_options: dict = field(default_factory=dict)  # options of the backend (base_url, model, ...)
    prior: str = "templates"  # text-to-shape prior: templates or point_e
    nearest: bool = False  # sculpt the prior's nearest template where the prompt matches none well enough
    llm_fallback: str | None = None  # 'rule': the rule-based reasoner answers where the LLM stops answering
    action_model: str | None = None  # checkpoint of the grasp model (sculpt train actions); pipeline only
    # pipeline: grasps from the action 'model', from the geometric 'rule' (a baseline), or 'model_or_rule': the
    # model's grasp, and the rule's where the grasp check rejects the model's (each step records which)
    grasps: str = "model_or_rule"
    # pipeline: presses (for 'flatten') from the geometric 'rule' (pipeline.subgoal.press_rule), a learned press
    # 'model' (press_model: `sculpt train actions --set primitive=press`), or 'model_and_rule': both as candidates
    # (the effect model chooses; without it the model's is made), the rule's alone where no press_model is given
    press_source: str = "model_and_rule"
    press_model: str | None = None  # checkpoint of the press model; pipeline only
    # pipeline: try each candidate action on a simulated copy of the perceived clay (the trial's preset) and make
    # the one that brings it closest to the sub-goal (pipeline.subgoal.effect_model); False: the geometric check alone
    effect_model: bool = True
    # pipeline, with the effect model: act on the 'first' of a sub-goal answer's modifications the model predicts
    # brings the clay closer, or predict them all and act on the 'best' (the one it predicts brings it closest)
    subgoal_choice: str = "first"
    # pipeline, with the effect model: what a candidate is scored on: the prior's shape's visible 'surface' against
    # the model clay's (what cameras compare), or its 'solid' against all the model's particles (more faithful per
    # action at `ci`, but it stops the flat shapes early at `default`: BENCHMARKS.md `## shapes`)
    effect_target: str = "surface"
    # pipeline, with the effect model: the predicted relative gain an action needs to be made (None: the target's
    # default, pipeline.subgoal.effect_model MIN_GAIN for 'surface', MIN_GAIN_SOLID for 'solid')
    effect_min_gain: float | None = None
    # pipeline: the form of the reasoner's modifications that name none (pipeline.geometry.modify.VOLUME_FORMS):
    # 'kept' (the clay's volume kept: DESIGN.md "Sub-goals") or 'paper' (the paper's one-axis forms)
    subgoal_volume: str = "kept"
    # pipeline: actions one sub-goal is pursued for at most (K), the clay perceived again after each, before the
    # reasoner is asked again (1: a new sub-goal after every action)
    subgoal_actions: int = 3
    # pipeline, with the effect model: where the reasoner says done or nothing it proposes can be made, a flatten
    # of each of this many clusters standing highest is tried, the first predicted to help made (0, the default:
    # refinement ends; at `ci`, seed 0, 4 took the pyramid from 4.9% to 0.5% closer and the airplane from 5.9% to
    # 1.6% in 24 actions each: the effect model's predicted gains of these presses are not the clay's)
    own_presses: int = 0
    goal_file: str | None = None  # a user's goal cloud (.ply/.npy/.npz) for goal.ply instead of the smooth goal
    max_refine_steps: int = 24  # refinement actions (grasps and presses) at most; the sculptor may say done earlier
    max_failed_subgoals: int = 2  # sub-goal requests that fail every retry before the trial fails
    render_cameras: tuple = ("top", "iso")  # views written at every step (224 px) and at the end
    final_px: tuple = (224, 512)  # image sizes of the final views (CLIP, raters)
    step_px: int = 224  # image size of the per-step views
    # oracle only: candidate grasps and presses tried per refinement step and the improvement that counts
    oracle_candidates: int = 8
    oracle_presses: int = 8
    oracle_min_gain: float = 0.002  # relative decrease of the distance to the goal needed to act
    # oracle only: where no single action (or squeeze and press) lowers the objective, sequences of two plans are
    # tried from this many of the best first ones (0: greedy alone, the oracle of before 2026-12-25)
    oracle_beam: int = 3
    # oracle only: the weight of the height-map term of its objective (pipeline.runner.oracle.SearchObjective: the
    # clay's top as seen from above against the goal's); 0: the whole-shape distance alone
    oracle_surface_weight: float = 0.0
    # oracle only: also try presses at the seams between neighbouring cells (pipeline.runner.oracle.seam_centres)
    oracle_seam_presses: bool = False

    def __post_init__(self):
        # stored configs come back from JSON with lists; keep one form so that configs compare equal
        self.render_cameras = tuple(self.render_cameras)
        self.final_px = tuple(int(px) for px in self.final_px)

    def differences(self, stored: dict) -> list[str]:
        """Fields in which ``stored`` (a config as trial.json holds it) differs from this config,
        compared in JSON form (tuples are lists there)."""
        import json
        from dataclasses import asdict

        from pipeline.common.io import dumps

        given = json.loads(dumps(asdict(self)))
        # a field added after the trial was written counts as its default (the behaviour it ran with)
        stored = {**json.loads(dumps(asdict(type(self)()))), **stored}
        from .sculptors import SCULPTORS, unused_fields

        # a field this source's sculptor never reads changes nothing
        unused = unused_fields(self.source) if self.source in SCULPTORS else set()
        return sorted(k for k in (set(stored) | set(given)) - unused if stored.get(k) != given.get(k))

    def validate(self) -> "TrialConfig":
        """Check the fields before anything is written; bad values raise InputError naming the field."""
        from pipeline.common.errors import InputError

        if not isinstance(self.prompt, str) or not self.prompt.strip():
            raise InputError("the prompt is empty", field="prompt", value=self.prompt)
        from pipeline.world.config import preset_names

        if self.preset not in preset_names():
            raise InputError(f"unknown world preset. Available: {', '.join(preset_names())}", field="preset",
                             value=self.preset)
        from pipeline.world.config import load_preset

        load_preset(self.preset, dict(self.world))  # bad override: InputError naming the field
        from pipeline.world.base import WORLDS

        if self.world_backend not in WORLDS:
            raise InputError(f"unknown clay world. Registered: {', '.join(WORLDS.names())}", field="world_backend",
                             value=self.world_backend)
        from pipeline.llm.guard import check_fallback

        check_fallback(self.llm_fallback, field="llm_fallback")
        if self.goal_file is not None:
            from .goal import load_goal_file

            load_goal_file(self.goal_file)  # a file that does not parse: InputError naming it
        from .sculptors import SCULPTORS

        if self.source not in SCULPTORS:
            raise InputError(f"unknown sculptor. Available: {', '.join(SCULPTORS.names())}", field="source",
                             value=self.source)
        if int(self.max_refine_steps) < 0:
            raise InputError("max_refine_steps must be 0 or more", field="max_refine_steps", value=self.max_refine_steps)
        if self.grasps not in GRASP_SOURCES:
            raise InputError("grasps must be 'model' (the action model), 'rule' (pipeline.subgoal.grasp_rule) or "
                             "'model_or_rule' (the rule where the check rejects the model's)",
                             field="grasps", value=self.grasps)
        if self.press_source not in PRESS_SOURCES:
            raise InputError(f"press_source must be one of {', '.join(PRESS_SOURCES)}", field="press_source",
                             value=self.press_source)
        if self.subgoal_choice not in SUBGOAL_CHOICES:
            raise InputError(f"subgoal_choice must be one of {', '.join(SUBGOAL_CHOICES)}", field="subgoal_choice",
                             value=self.subgoal_choice)
        if self.effect_target not in EFFECT_TARGETS:
            raise InputError(f"effect_target must be one of {', '.join(EFFECT_TARGETS)}", field="effect_target",
                             value=self.effect_target)
        if self.effect_min_gain is not None and not 0.0 <= float(self.effect_min_gain) < 1.0:
            raise InputError("effect_min_gain must be in [0, 1) (a relative gain) or None", field="effect_min_gain",
                             value=self.effect_min_gain)
        from pipeline.geometry.modify import VOLUME_FORMS

        if self.subgoal_volume not in VOLUME_FORMS:
            raise InputError(f"subgoal_volume must be one of {', '.join(VOLUME_FORMS)}", field="subgoal_volume",
                             value=self.subgoal_volume)
        if isinstance(self.subgoal_actions, bool) or not isinstance(self.subgoal_actions, int) \
                or self.subgoal_actions < 1:
            raise InputError("subgoal_actions (K, the actions one sub-goal is pursued for) must be an integer of "
                             "at least 1", field="subgoal_actions", value=self.subgoal_actions)
        if not 0.0 <= float(self.oracle_surface_weight) <= 10.0:
            raise InputError("oracle_surface_weight must be in [0, 10]", field="oracle_surface_weight",
                             value=self.oracle_surface_weight)
        if isinstance(self.own_presses, bool) or not isinstance(self.own_presses, int) or self.own_presses < 0:
            raise InputError("own_presses must be an integer of 0 or more", field="own_presses", value=self.own_presses)
        if isinstance(self.oracle_beam, bool) or not isinstance(self.oracle_beam, int) or self.oracle_beam < 0:
            raise InputError("oracle_beam must be an integer of 0 or more", field="oracle_beam", value=self.oracle_beam)
        from .sculptors import traits

        traits(self.source).check(self)  # what only this sculptor reads (the pipeline: its action model)
        return self
