"""The template prior on prompts it was not tuned to (pipeline/prior/calibration/everyday_prompts.tsv,
written before the wider library), and the match threshold against its calibration prompts."""

from __future__ import annotations

import pytest

from pipeline.prior.calibrate import (
    LabelledPrompt,
    Scored,
    calibration_prompts,
    choose_threshold,
    counts_at,
    everyday_prompts,
    read_labelled,
    score_prompts,
)
from pipeline.prior.shapes import TEMPLATES
from pipeline.prior.templates import MATCH_THRESHOLD, NoTemplateMatch, TemplatePrior
from pipeline.common.errors import InputError


@pytest.fixture(scope="module")
def prior():
    return TemplatePrior()


@pytest.fixture(scope="module")
def everyday(prior):
    return score_prompts(prior, everyday_prompts(names=set(TEMPLATES)))


def test_the_everyday_set_is_forty_prompts_with_refusals_among_them():
    rows = everyday_prompts(names=set(TEMPLATES))
    assert len(rows) == 40 and sum(not r.acceptable for r in rows) == 4


def test_most_everyday_prompts_get_a_shape_a_person_would_accept(everyday):
    good = [s for s in everyday if s.score >= MATCH_THRESHOLD and s.template in s.acceptable]
    assert len(good) >= 0.8 * len(everyday)


def test_no_everyday_prompt_is_silently_planned_as_another_shape(everyday, prior):
    for s in everyday:
        if s.template in s.acceptable:
            continue
        with pytest.raises(NoTemplateMatch) as e:  # refused, naming the nearest templates
            prior.check(s.prompt)
        assert all(name in str(e.value) for name, _ in s.nearest) and "--nearest" in str(e.value)


def test_nearest_accepts_a_refused_prompt_and_says_so(prior):
    out = prior.check("a giraffe", nearest=True)
    assert out["accepted"] == "nearest" and out["score"] < out["threshold"] == MATCH_THRESHOLD


def test_the_threshold_in_use_is_the_one_the_calibration_prompts_choose(prior):
    scored = score_prompts(prior, calibration_prompts(names=set(TEMPLATES)))
    chosen = choose_threshold(scored)
    assert chosen.threshold == pytest.approx(MATCH_THRESHOLD)
    assert chosen.precision >= 0.95 and chosen.recall >= 0.8
    assert not [s.prompt for s in scored if s.score >= 1.0]  # every calibration prompt tests the embedding


def _s(score, template, acceptable):
    return Scored("p", tuple(acceptable), template, score, ())


def test_counts_follow_the_definitions():
    scored = [_s(0.9, "a", ["a"]), _s(0.8, "b", ["a"]), _s(0.4, "a", ["a"]), _s(0.3, "c", []), _s(0.7, "c", [])]
    c = counts_at(scored, 0.5)
    assert (c.tp, c.fp, c.fn, c.tn) == (1, 2, 1, 1)
    assert c.precision == pytest.approx(1 / 3) and c.recall == pytest.approx(1 / 3)  # 3 prompts had a shape
    assert c.f_beta(0.5) == pytest.approx(1.25 * (1 / 3) * (1 / 3) / (0.25 * (1 / 3) + 1 / 3))
    # the smallest threshold with the best F0.5: above 0.8 nothing wrong is accepted, one right one is
    assert choose_threshold(scored, sweep=[0.3, 0.5, 0.75, 0.85, 0.95]).threshold == 0.85


def test_a_bad_calibration_line_names_the_file_and_line(tmp_path):
    f = tmp_path / "p.tsv"
    f.write_text("# header\na house\thouse\na thing without a tab\n")
    with pytest.raises(InputError, match=r"p.tsv:3"):
        read_labelled(f)
    f.write_text("a house\thovse\n")
    with pytest.raises(InputError, match="hovse"):
        read_labelled(f, names=set(TEMPLATES))
    f.write_text("a dodo\t-\n")
    assert read_labelled(f) == [LabelledPrompt("a dodo", (), "p.tsv:1")]
