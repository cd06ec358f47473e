"""Which points are scored as the clay: clusters.npz, perception of a coloured capture, or the cloud."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation.clay import ClayConfig, final_clay, step_clay
from evaluation.scores import ScoreConfig, check_score_config
from pipeline.common.errors import InputError
from pipeline.trial import TrialWriter

synthetic = pytest.importorskip("pipeline.perception.synthetic", reason="pipeline.perception is not in this checkout")

CELLS = [(2, 2, 0), (1, 2, 0), (3, 2, 0), (2, 2, 1)]


@pytest.fixture(scope="module")
def capture_trial(tmp_path_factory):
    """A trial whose clouds are coloured scene captures (clay + table), one step without clusters.npz."""
    rng = np.random.default_rng(5)
    cap = synthetic.synthetic_capture(synthetic.balls_particles(CELLS, 300, rng), rng)
    root = tmp_path_factory.mktemp("cap") / "t"
    w = TrialWriter.create(root, prompt="line", seed=0, config={}, shape="line")
    w.write_step(0, action={}, cloud=cap.points, colors=cap.colors)
    w.write_final(cloud=cap.points, colors=cap.colors)
    return root, cap


def test_score_clay_auto_perceives_a_coloured_capture(capture_trial):
    root, cap = capture_trial
    state = step_clay(root / "steps" / "0000", root, ClayConfig())
    assert state.origin == "steps/0000/cloud.ply (perceived)"
    assert 0 < len(state.points) < len(cap.points)  # table and background removed
    assert state.clusters_llm.shape == (10, 50, 3)
    # the clay sits on the table, inside the workspace
    assert state.points[:, 2].min() > -0.005 and np.abs(state.points[:, :2]).max() < 0.08
    final = final_clay(root, root / "steps" / "0000", ClayConfig())
    assert final.origin == "final/cloud.ply (perceived)"


def test_score_clay_sources_cloud_and_clusters(capture_trial):
    root, cap = capture_trial
    raw = step_clay(root / "steps" / "0000", root, ClayConfig(source="cloud"))
    assert raw.origin == "steps/0000/cloud.ply" and len(raw.points) == len(cap.points)
    assert step_clay(root / "steps" / "0000", root, ClayConfig(source="clusters")) is None  # no clusters.npz
    with pytest.raises(InputError, match="clay.source"):
        check_score_config(ScoreConfig(clay=ClayConfig(source="nope")))


def test_score_clay_prefers_clusters_npz(tmp_path):
    from evaluation.synthetic import make_synthetic_trial

    root = make_synthetic_trial(tmp_path / "s", steps=2, points=400)
    state = step_clay(root / "steps" / "0001", root, ClayConfig())
    assert state.origin == "steps/0001/clusters.npz" and state.points.shape == (400, 3)
    final = final_clay(root, root / "steps" / "0001", ClayConfig())
    assert final.origin == "final/cloud.ply"  # no colours: an already segmented cloud
