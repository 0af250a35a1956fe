"""The shipped demo model: it loads by default and generalises to freshly generated scenes."""

import numpy as np
import pytest

from core_model import Scorer
from core_model.data.dataset import MLUFIDataset
from core_model.data.synth import generate
from core_model.model.paths import BUNDLED_DEMO
from core_model.scoring.evaluate import confusion, predict

pytestmark = pytest.mark.skipif(not (BUNDLED_DEMO / "config.json").is_file(),
                                reason="the demo model is not shipped in this checkout")


def test_the_demo_model_is_the_default_and_small():
    scorer = Scorer.default()
    assert scorer.config.region_features == "cnn"
    assert (BUNDLED_DEMO / "model.safetensors").stat().st_size <= 20e6


@pytest.mark.parametrize("domain, images", [("tabletop", 8), ("room", 24)])
def test_the_demo_model_beats_90_percent_on_new_scenes(tmp_path, domain, images):
    """A test set the model never saw: new seed, every image in the test split."""
    data = tmp_path / domain
    generate(domain, data, images, seed=424242, fractions=(0, 0, 1), progress=False)
    scorer = Scorer.default()
    ds = MLUFIDataset(data, "test", scorer.config, scorer.tokenizer, size=None, seed=7,
                      progress=False)
    metrics = confusion(np.array([s.label for s in ds.samples]), predict(scorer.model, ds) > 0.5)
    assert metrics["n"] >= 200
    assert metrics["accuracy"] > 0.90, metrics
