"""The rule-based reasoner: NOT an LLM. It answers every role geometrically from the shape prior.

It is the offline default, the baseline the LLM backends are compared with, and what the default
tests use. It reads the request's ``payload`` (never the prompt text), reaches the prior through
``payload['shape_prompt']`` and writes its answer as JSON text, so the answer goes through the same
extraction, validation, caching and logging as a model's reply. The rules:

- assistance: need_help = the prior's occupancy has more than one layer (a 3-D shape, where the
  paper found the LLM alone hallucinates); flat shapes are planned from a blank grid.
- planner: add the prior-occupied cells not yet placed, bottom-up (k, then i, then j), at most
  ``layers_per_call`` layers per call (starting at the lowest layer with a missing cell), each only
  if supported by the placed cells or by cells earlier in the same answer.
- removal: remove placed cells outside the prior's body (its occupancy less strays: small parts apart
  from the shape, as a noisy Point-E cloud leaves; PriorResult.body_cells), top-down; a cell is removed
  only if every placed cell above it in its column is removed too (so support holds). The planner role
  places what the prior proposes, strays included, so the removal role takes them out: Algorithm 1's
  add-then-remove loop, visible in plan.json's iterations.
- termination: done when the placed set equals the prior's body, or when the last add and the
  last remove both changed nothing.
- subgoal: the smooth goal of the prior's shape for the prior's cells (pipeline.prior.goal: the
  shape with the clay's volume), its visible surface aligned to the clay (pipeline.prior.align; the
  cameras see surfaces too). First the join pass: lengthen along its bar every ball set on a diagonal
  that the clay still shows as placed (pipeline.subgoal.join.bar_lengthenings: the cameras cannot see
  seams of 3-5 mm close, but they see which balls were never worked); then, where the clay is in more
  pieces than the shape, lengthen clusters toward the nearest other piece (pipeline.subgoal.join); these
  join lengthenings are in the paper's form (JOIN_VOLUME: a squeeze of a placed ball makes it longer and
  taller, which the volume-kept form, lower too, refuses);
  otherwise greedily pick the modifications, of single clusters and (``subgoal_groups``) of the clusters'
  layers, bars and whole shape, that most reduce the chamfer distance (pipeline.subgoal.search), in the
  form the request names (``payload['volume']``, volume-kept by default), never one the request lists as
  unavailable; done when none
  improves it by the margin (``subgoal_margin``, 2%; with ``subgoal_step_margin``, e.g. 0.0067, when
  the answer's modifications do not improve it by the margin together, each by the step margin).
- rating: chamfer distance between the clay and the aligned template -> 1..5
  (pipeline.prior.align.rate_clay documents the scale).
"""

from __future__ import annotations

import json

import numpy as np

from pipeline.llm.base import BackendError, LLMBackend, LLMRequest

KIND = "rule-based reasoner (not an LLM)"
JOIN_VOLUME = "paper"  # the form of the join pass's lengthenings, whatever the request's (recorded in each)


def _cellset(cells) -> set[tuple[int, int, int]]:
    return {tuple(int(v) for v in c) for c in cells or []}


class RuleReasoner(LLMBackend):
    """The rule-based reasoner (not an LLM): geometric answers from the shape prior, behind the LLM
    interface (the rules are in the module docstring)."""

    name = "rule"
    is_llm = False

    def __init__(self, prior: str = "templates", seed: int = 0, layers_per_call: int = 1,
                 max_modifications: int = 3, subgoal_margin: float = 0.02, subgoal_step_margin: float | None = None,
                 subgoal_groups: bool = True, max_retries: int = 0, cache_dir: str | None = None):
        super().__init__("rule-based", max_retries=max_retries, cache_dir=cache_dir)
        self.prior_name = prior
        self.seed = int(seed)
        self.layers_per_call = max(1, int(layers_per_call))
        self.max_modifications = max(1, int(max_modifications))
        self.subgoal_margin = float(subgoal_margin)
        self.subgoal_step_margin = None if subgoal_step_margin is None else float(subgoal_step_margin)
        self.subgoal_groups = bool(subgoal_groups)  # also propose sub-goals over layers, bars and the whole shape

    def describe(self) -> dict:
        return {**super().describe(), "reasoner": KIND, "prior": self.prior_name}

    def prior(self, shape: str):
        from pipeline.prior import shape_prior

        return shape_prior(shape, name=self.prior_name, seed=self.seed)

    # --- LLMBackend ---------------------------------------------------------------------------
    def _complete(self, messages: list[dict], request: LLMRequest) -> str:
        payload = request.payload or {}
        shape = payload.get("shape_prompt")
        if not isinstance(shape, str) or not shape.strip():
            raise BackendError("the rule-based reasoner needs payload['shape_prompt']")
        answer = getattr(self, f"_{request.role}")(shape, payload)
        return json.dumps(answer)

    # --- one method per role ------------------------------------------------------------------
    def _assistance(self, shape: str, payload: dict) -> dict:
        pr = self.prior(shape)
        layers = int(pr.occupancy.any(axis=(0, 1)).sum())
        need = layers > 1
        return {"need_help": need,
                "reason": f"rule: the prior '{pr.name}' spans {layers} layer(s); "
                          + ("a 3-D shape, start from the prior" if need else "a flat shape, plan from a blank grid")}

    def _planner(self, shape: str, payload: dict) -> dict:
        target = self.prior(shape).cells()  # bottom-up order
        placed = _cellset(payload.get("occupancy"))
        missing = [c for c in target if tuple(c) not in placed]
        if not missing:
            return {"add": [], "reason": "rule: every prior cell is placed"}
        k_max = min(c[2] for c in missing) + self.layers_per_call - 1
        have = set(placed)
        add = []
        for c in missing:
            t = tuple(c)
            if c[2] > k_max:
                break
            if c[2] == 0 or (t[0], t[1], t[2] - 1) in have:
                if not any((t[0], t[1], kk) in have for kk in range(t[2] + 1, 5)):
                    add.append(list(t))
                    have.add(t)
        return {"add": add, "reason": f"rule: {len(add)} supported prior cell(s) up to layer {k_max}"}

    def _removal(self, shape: str, payload: dict) -> dict:
        target = _cellset(self.prior(shape).body_cells())
        placed = _cellset(payload.get("occupancy"))
        remove: set[tuple[int, int, int]] = set()
        for c in sorted(placed, key=lambda c: -c[2]):  # top-down
            if c in target:
                continue
            above = [(c[0], c[1], kk) for kk in range(c[2] + 1, 5) if (c[0], c[1], kk) in placed]
            if all(a in remove for a in above):
                remove.add(c)
        out = sorted(remove, key=lambda c: (-c[2], c[0], c[1]))
        return {"remove": [list(c) for c in out], "reason": f"rule: {len(out)} placed cell(s) outside the prior's body"}

    def _termination(self, shape: str, payload: dict) -> dict:
        target = _cellset(self.prior(shape).body_cells())
        placed = _cellset(payload.get("occupancy"))
        if placed == target:
            return {"done": True, "reason": "rule: the placed cells equal the prior's body (occupancy less strays)"}
        hist = payload.get("history") or []
        acts = {h.get("action"): h for h in hist[-2:]}
        if len(hist) >= 2 and set(acts) == {"add", "remove"} and not any(h.get("applied") for h in hist[-2:]):
            return {"done": True, "reason": "rule: the last add and remove changed nothing"}
        return {"done": False, "reason": f"rule: {len(target - placed)} prior cell(s) missing, "
                                         f"{len(placed - target)} extra"}

    def _clay(self, payload: dict) -> np.ndarray:
        arr = np.asarray(payload.get("clusters"), dtype=np.float64)
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise BackendError(f"payload['clusters'] must be (K, L, 3), got {arr.shape}")
        return arr

    def _subgoal(self, shape: str, payload: dict) -> dict:
        from pipeline.prior.align import align_template
        from pipeline.prior.goal import goal_for
        from pipeline.subgoal.join import bar_lengthenings, join_modifications
        from pipeline.subgoal.search import greedy_modifications

        clusters = self._clay(payload)
        cells = self.prior(shape).body_cells()
        goal = goal_for(shape, cells, prior=self.prior_name, seed=self.seed)
        template, cd = align_template(goal.surface, clusters.reshape(-1, 3))
        unavailable = payload.get("unavailable") or ()
        volume = payload.get("volume", "kept")  # the form the request asks modifications in
        # the join pass's lengthenings are squeezes of placed balls, tuned on the paper's form (the ball twice as long
        # at its height): a squeeze raises what it narrows, so the volume-kept form (lower as well) rejects them
        fresh = bar_lengthenings(clusters, goal.cloud, cells, exclude=unavailable, volume=JOIN_VOLUME)
        if fresh:
            return {"done": False, "modifications": [m.to_dict() for m in fresh[:self.max_modifications]],
                    "reason": f"rule: {len(fresh)} ball(s) of the shape's bars still as placed (as wide and as tall "
                              f"as a ball): lengthen each along its bar before pressing, so the seams close"}
        joins = join_modifications(clusters, template, exclude=unavailable, volume=JOIN_VOLUME)
        if joins:
            return {"done": False, "modifications": [m.to_dict() for m in joins[:self.max_modifications]],
                    "reason": "rule: the clay is in more pieces than the shape: lengthen toward the nearest piece"}
        res = greedy_modifications(clusters, template, max_modifications=self.max_modifications,
                                   margin=self.subgoal_margin, step_margin=self.subgoal_step_margin,
                                   exclude=unavailable, volume=volume, groups=self.subgoal_groups)
        if res.done:
            return {"done": True, "modifications": [],
                    "reason": f"rule: no modification improves the chamfer distance to the shape's surface "
                              f"({cd * 1000:.2f} mm) by the margin"}
        return {"done": False, "modifications": [m.to_dict() for m in res.modifications],
                "reason": f"rule: chamfer to the shape's surface {res.distances[0] * 1000:.2f} -> "
                          f"{res.distances[-1] * 1000:.2f} mm"}

    def _rating(self, shape: str, payload: dict) -> dict:
        from pipeline.prior.align import rate_clay

        pr = self.prior(shape)
        rating, cd, iou = rate_clay(pr.cloud, self._clay(payload).reshape(-1, 3))
        return {"rating": int(rating),
                "reason": f"rule: chamfer {cd * 1000:.2f} mm, voxel IoU {iou:.2f} against the '{pr.name}' template"}
