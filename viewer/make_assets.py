"""Rebuild the bundled example scene (viewer/assets) from the synthetic generator.

    python -m viewer.make_assets [--seed 0]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from .regions import EXAMPLE_IMAGE, EXAMPLE_REGIONS, generated_scene


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        image, regions = generated_scene(Path(tmp) / "scene", seed=args.seed)
        EXAMPLE_IMAGE.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(image, EXAMPLE_IMAGE)
        shutil.copyfile(regions, EXAMPLE_REGIONS)
    print(f"wrote {EXAMPLE_IMAGE} and {EXAMPLE_REGIONS}")


if __name__ == "__main__":
    main()
