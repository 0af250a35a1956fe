"""Draw a synthetic tabletop scene and open it in tdu-viewer with its regions file.

    python examples/view_generated_scene.py --out /tmp/scene --seed 3
    # then open the printed URL; Ctrl-C stops the server

The regions file is what `tdu-viewer --regions` reads: {"boxes": [[x1, y1, x2, y2], ...],
"instructions": [...]}; here the boxes come from the simulated detector used in training.
"""

import argparse
import sys

from viewer.cli import main as viewer
from viewer.regions import generated_scene

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="generated_scene", help="folder for the scene's files")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--checkpoint", help="default: the shipped demo model")
parser.add_argument("--port", type=int, default=8080)
args = parser.parse_args()

image, regions = generated_scene(args.out, seed=args.seed)
print(f"scene: {image}\nregions: {regions}", flush=True)
argv = ["--image", str(image), "--regions", str(regions), "--port", str(args.port)]
if args.checkpoint:
    argv += ["--checkpoint", args.checkpoint]
sys.exit(viewer(argv))
