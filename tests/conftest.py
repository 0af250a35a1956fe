import json
from pathlib import Path

import numpy as np
import pytest
import torch

from core_model import InstructionTokenizer, Scene, TargetDependentUniter, make_config
from core_model.data.synth.dataset import generate


@pytest.fixture(scope="session")
def tokenizer() -> InstructionTokenizer:
    return InstructionTokenizer()


@pytest.fixture()
def tiny_model() -> TargetDependentUniter:
    torch.manual_seed(0)
    return TargetDependentUniter(make_config("tiny")).eval()


def random_scene(num_regions: int, feature_dim: int, seed: int = 0, with_image: bool = True,
                 width: int = 160, height: int = 120) -> Scene:
    rng = np.random.default_rng(seed)
    x1 = rng.uniform(0, width * 0.7, num_regions)
    y1 = rng.uniform(0, height * 0.7, num_regions)
    w = rng.uniform(8, width * 0.3, num_regions)
    h = rng.uniform(8, height * 0.3, num_regions)
    boxes = np.stack([x1, y1, x1 + w, y1 + h], axis=1)
    image = rng.integers(0, 255, (height, width, 3), dtype=np.uint8) if with_image else None
    return Scene(boxes=boxes, image=image, width=width, height=height,
                 features=rng.normal(size=(num_regions, feature_dim)).astype(np.float32))


@pytest.fixture(scope="session")
def generated(tmp_path_factory) -> Path:
    """Six generated tabletop images, all in the test split: what the robustness sets perturb."""
    path = tmp_path_factory.mktemp("tab")
    generate("tabletop", path, 6, seed=5, progress=False, fractions=(0, 0, 1))
    return path


def split_lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in (path / "en.test.jsonl").read_text().splitlines()]
