"""The shipped demo model: it loads by default and generalises to freshly generated scenes."""

import numpy as np
import pytest

from core_model import Scorer
from core_model.data.dataset import MLUFIDataset
from core_model.data.scene import Scene, load_image
from core_model.data.synth import generate
from core_model.model.paths import BUNDLED_DEMO
from core_model.scoring.evaluate import confusion, predict
from viewer.regions import EXAMPLE_IMAGE, EXAMPLE_REGIONS, load_regions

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


def test_the_direction_word_moves_the_best_box_on_the_bundled_scene():
    """The bundled scene's lower left box holds two grey notebooks side by side: the viewer's
    example instructions name them only by the side they are on. The model shipped before the
    relation heads picked the same (left) notebook for both."""
    found = load_regions(EXAMPLE_REGIONS)
    scorer = Scorer.default()
    prepared = scorer.prepare(Scene(boxes=found.boxes, image=load_image(EXAMPLE_IMAGE)))
    left, right = (next(i for i in found.instructions if side in i)
                   for side in ("closest to the left edge", "on the far right"))
    centre_x = {}
    for name, text in (("left", left), ("right", right)):
        best = int(np.argmax(scorer.score(prepared, text).probs))
        x0, _, x1, _ = found.boxes[best]
        centre_x[name] = (x0 + x1) / 2
    # the two notebooks' centres lie about 100 px apart; their proposals overlap a little
    assert centre_x["right"] - centre_x["left"] > 50, centre_x
