"""The sub-goal contract (DESIGN.md "Sub-goals"): volume-kept modifications by default, the paper's forms
on request, and modifications of several clusters as one body."""

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.geometry.modify import (
    Modification,
    apply_modification,
    flatten,
    keep_volume,
    lengthen,
    modified_region,
    thin,
)


def _box(rng, size=(0.03, 0.01, 0.012), n=4000):
    return (rng.uniform(0, 1, size=(n, 3)) * np.asarray(size)).astype(np.float64)


def _extents(p):
    return np.ptp(p, axis=0)


@pytest.mark.parametrize("function,direction", [("lengthen", (1, 0, 0)), ("lengthen", (0.6, 0.8, 0)),
                                                 ("shorten", (1, 0, 0)), ("thin", (1, 0, 0)),
                                                 ("flatten", (0, 0, -1)), ("lengthen", (0, 0, 1))])
@pytest.mark.parametrize("weight", [0.25, 0.5, 1.0])
def test_kept_forms_keep_the_volume_and_rest_on_the_floor(rng, function, direction, weight):
    box = _box(rng)
    out = keep_volume(box, function, direction, weight)
    # a linear map about the centroid: its determinant is the volume ratio (s * (1/sqrt(s))^2 = 1)
    a = np.linalg.lstsq(np.c_[box - box.mean(0), np.ones(len(box))], out, rcond=None)[0][:3]
    assert abs(np.linalg.det(a)) == pytest.approx(1.0, abs=1e-9)
    assert out[:, 2].min() == pytest.approx(box[:, 2].min(), abs=1e-12)  # it rests where it rested
    np.testing.assert_allclose(out[:, :2].mean(0), box[:, :2].mean(0), atol=1e-12)


def test_kept_lengthen_is_longer_narrower_and_lower_where_the_paper_keeps_width(rng):
    box = _box(rng)
    kept = Modification(0, "lengthen", (1, 0, 0), 1.0).apply_to_cloud(box)
    paper = Modification(0, "lengthen", (1, 0, 0), 1.0, volume="paper").apply_to_cloud(box)
    np.testing.assert_allclose(paper, lengthen(box, (1, 0, 0), 1.0))
    e0, ek, ep = _extents(box), _extents(kept), _extents(paper)
    assert ek[0] == pytest.approx(2 * e0[0]) and ep[0] == pytest.approx(2 * e0[0])
    assert ek[1] == pytest.approx(e0[1] / np.sqrt(2)) and ek[2] == pytest.approx(e0[2] / np.sqrt(2))
    assert ep[1] == pytest.approx(e0[1]) and ep[2] == pytest.approx(e0[2])


def test_kept_flatten_lowers_and_widens_and_thin_raises(rng):
    box = _box(rng)
    flat = Modification(0, "flatten", (0, 0, -1), 1.0).apply_to_cloud(box)
    e0, ef = _extents(box), _extents(flat)
    assert ef[2] == pytest.approx(0.5 * e0[2])
    np.testing.assert_allclose(ef[:2], e0[:2] * np.sqrt(2))
    np.testing.assert_allclose(Modification(0, "flatten", (0, 0, -1), 1.0, "paper").apply_to_cloud(box),
                               flatten(box, 1.0))
    thinned = Modification(0, "thin", (1, 0, 0), 1.0).apply_to_cloud(box)
    et = _extents(thinned)
    assert et[1] == pytest.approx(0.5 * e0[1])
    assert et[0] == pytest.approx(e0[0] * np.sqrt(2)) and et[2] == pytest.approx(e0[2] * np.sqrt(2))
    np.testing.assert_allclose(Modification(0, "thin", (1, 0, 0), 1.0, "paper").apply_to_cloud(box),
                               thin(box, (1, 0, 0), 1.0))


def test_a_list_of_clusters_is_modified_as_one_body(rng):
    clusters = np.stack([_box(rng, n=256) + [0.015 * i, 0, 0] for i in range(4)])
    mod = Modification((1, 2), "lengthen", (1, 0, 0), 1.0)
    out = apply_modification(clusters, mod)
    np.testing.assert_array_equal(out[[0, 3]], clusters[[0, 3]])
    union = np.concatenate([clusters[1], clusters[2]])
    body = keep_volume(union, "lengthen", (1, 0, 0), 1.0)  # about the union's centroid, not each one's
    np.testing.assert_allclose(np.concatenate([out[1], out[2]]), body)
    np.testing.assert_allclose(modified_region(clusters, mod), body)
    assert np.ptp(body[:, 0]) == pytest.approx(2 * np.ptp(union[:, 0]))


def test_a_list_round_trips_and_records_its_form():
    mod = Modification.from_dict({"cluster": [3, 1, 2], "function": "flatten", "weight": 0.5}, n_clusters=10)
    assert mod.indices == (3, 1, 2) and mod.first == 3 and mod.volume == "kept"
    d = mod.to_dict()
    assert d["cluster"] == [3, 1, 2] and d["volume"] == "kept"
    assert Modification.from_dict(d, n_clusters=10) == mod
    one = Modification.from_dict({"cluster": [4], "function": "thin", "direction": [1, 0, 0], "weight": 0.5})
    assert one.cluster == 4 and one.to_dict()["cluster"] == 4
    paper = Modification.from_dict({"cluster": 0, "function": "thin", "direction": [1, 0, 0], "weight": 0.5},
                                   volume="paper")
    assert paper.volume == "paper" and paper.to_dict()["volume"] == "paper"
    # a record written before the field: the paper's form, as it was made
    old = Modification.from_record({"cluster": 0, "function": "thin", "direction": [1, 0, 0], "weight": 0.5})
    assert old.volume == "paper"


@pytest.mark.parametrize("cluster,text", [([], "empty"), ([1, 10], "outside"), ([2, 2], "repeats"),
                                          (12, "outside"), ([1, "a"], "integer")])
def test_bad_cluster_lists_are_refused_naming_the_field(cluster, text):
    with pytest.raises(InputError) as e:
        Modification.from_dict({"cluster": cluster, "function": "flatten", "weight": 0.5}, n_clusters=10)
    assert "field 'cluster'" in str(e.value) and text in str(e.value)


def test_an_unknown_volume_form_is_refused():
    with pytest.raises(InputError, match="field 'volume'"):
        Modification.from_dict({"cluster": 0, "function": "flatten", "weight": 0.5, "volume": "lots"})
