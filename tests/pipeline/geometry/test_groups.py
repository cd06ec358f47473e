"""The groups a sub-goal may modify as one body: layers bottom first, bars in a layer, the whole shape."""

import numpy as np

from pipeline.geometry.groups import cluster_groups, describe_groups


def _clusters(centres, rng):
    return np.stack([np.asarray(c) + rng.normal(scale=0.002, size=(64, 3)) for c in centres])


def test_a_two_layer_stack_has_its_layers_and_the_whole_shape():
    rng = np.random.default_rng(0)
    cents = [(x, y, 0.0075) for x in (-0.0075, 0.0075) for y in (-0.0075, 0.0075)]
    cents += [(x, y, 0.0225) for x in (-0.0075, 0.0075) for y in (-0.0075, 0.0075)]
    groups = cluster_groups(_clusters(cents, rng))
    kinds = [(g.kind, g.indices) for g in groups]
    assert ("layer", (0, 1, 2, 3)) in kinds and ("layer", (4, 5, 6, 7)) in kinds
    assert kinds[-1] == ("whole", tuple(range(8)))
    bars = [g for g in groups if g.kind == "bar"]
    assert bars and all(len(g.indices) == 2 and set(g.indices) <= {0, 1, 2, 3} | {4, 5, 6, 7} for g in bars)
    assert len({g.indices for g in groups}) == len(groups)  # no group twice


def test_a_flat_line_is_one_bar_which_is_the_whole_shape():
    rng = np.random.default_rng(1)
    groups = cluster_groups(_clusters([(0.015 * i, 0.0, 0.0075) for i in range(-2, 3)], rng))
    assert [(g.kind, g.indices) for g in groups] == [("whole", (0, 1, 2, 3, 4))]
    text = describe_groups(_clusters([(0.015 * i, 0.0, 0.0075) for i in range(-2, 3)], rng))
    assert "[0, 1, 2, 3, 4]: the whole shape" in text
