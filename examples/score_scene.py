"""Score a scene from Python: rank the candidate regions and show where one word looks.

    python examples/score_scene.py                           # bundled example scene, demo model
    python examples/score_scene.py --image photo.png --regions boxes.json \
        --checkpoint runs/demo --instruction "grab the red can" --word red
"""

import argparse

from core_model import Scorer
from core_model.scoring.attention import word_to_regions
from viewer.regions import scene_from_files

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--image", help="scene image; default: the viewer's bundled example")
parser.add_argument("--regions", help="regions JSON (boxes); default: proposed regions")
parser.add_argument("--checkpoint", help="checkpoint folder; default: the shipped demo model")
parser.add_argument("--instruction", default="grab the red bottle in the upper left box")
parser.add_argument("--word", default="red", help="a word of the instruction")
parser.add_argument("--top", type=int, default=5)
args = parser.parse_args()

scorer = Scorer.from_checkpoint(args.checkpoint) if args.checkpoint else Scorer.default()
scene, _ = scene_from_files(args.image, args.regions)
prepared = scorer.prepare(scene)                 # once per scene: crops or features as tensors
result = scorer.score(prepared, args.instruction, attention=True)

print(f"{args.instruction!r}: {len(scene)} candidates")
for rank, k in enumerate(result.ranked()[:args.top], start=1):
    x1, y1, x2, y2 = scene.boxes[k].round().astype(int)
    print(f"{rank:2d}. region {k:2d}  p={result.probs[k]:.4f}  box=({x1}, {y1}, {x2}, {y2})")

oov = result.encoding.oov_words
if oov:
    print("out of vocabulary: " + ", ".join(f"{w.text} -> {' '.join(w.pieces)}" for w in oov))

words = [w for w in result.encoding.words if w.text.lower() == args.word.lower()]
if not words:
    raise SystemExit(f"{args.word!r} is not a word of the instruction")
best = result.best
# rows: word pieces, columns: context regions; mean over layers and heads, best candidate's sequence
block = word_to_regions(result.attention[best], result.layout, layer="mean", head="mean")
weights = block[words[0].positions].mean(axis=0)
print(f"\nattention of {args.word!r} to each region (candidate {best}'s sequence, mean over "
      f"layers and heads):")
for k in weights.argsort()[::-1][:args.top]:
    print(f"  region {k:2d}  {weights[k]:.4f}  {'#' * int(round(40 * weights[k] / weights.max()))}")
