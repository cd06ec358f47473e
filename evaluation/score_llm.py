"""The LLM rating (the paper's): the LLM rates the final clusters against the prompt, 1-5."""

from __future__ import annotations

from pipeline.trial import layout

from .clay import from_npz
from .llm_rating import RatingResult, rate_clusters
from .registry import SCORES, Score, ScoreOutput, TrialView


def llm_block(scorer, view: TrialView) -> ScoreOutput:
    backend, reason = scorer.llm_backend()
    name = scorer.cfg.llm.backend
    if backend is None:
        out = RatingResult(False, name, None, reason, 0).to_json()
        return ScoreOutput(out, {"llm": out.get("rating")})
    clusters, origin = None, None
    final = view.final
    state = final.clay() if final is not None else None
    if state is not None and state.clusters_llm is not None:
        clusters, origin = state.clusters_llm, state.origin
    else:  # the last step's clusters
        reader = view.reader
        for st in reversed(reader.steps()):
            npz = from_npz(st.path / layout.CLUSTERS_NPZ, reader.root)
            if npz is not None and npz.clusters_llm is not None:
                clusters, origin = npz.clusters_llm, npz.origin
                break
    out = rate_clusters(view.shape, clusters, backend, name).to_json()
    out["clusters_from"] = origin
    return ScoreOutput(out, {"llm": out.get("rating")})


SCORES.register(Score("llm", "llm_rating", ("llm",), ("clusters",), llm_block, timing="llm_s"))
