"""Can a model learn the box words from swapped-box pairs alone? With and without place heads.

    python scripts/swap_only_saddle.py --checkpoint runs/demo-geo-x10/best --place-aux 0
    python scripts/swap_only_saddle.py --checkpoint runs/demo-geo-x10/best --place-aux 1
    python scripts/swap_only_saddle.py --checkpoint CKPT --fresh --lr 5e-4 ...

(runs/demo-geo-x10/best: the demo model shipped before the place heads, core_model/demo_model at
commit 997673f.)

Every batch holds 32 (--pairs) tabletop training targets under their instruction (label 1) and
under the same instruction with another box named (label 0): the region, the context and every
other word are the same, so only the box words against the candidate's position can tell them
apart. Prints the match loss every 50 steps (--log-every; log 2 = 0.693 is chance) and, every 200
(--eval-every), how the held-out swapped test pairs fare. --place-aux adds `PlaceHeads` (what
`tdu train --place-aux` trains with); --fresh starts the transformer from the text model's
weights, keeping only the region CNN.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from core_model.data.dataset import MLUFIDataset
from core_model.model.architectures import build_model
from core_model.model.checkpoint import load_checkpoint
from core_model.scoring.evaluate import predict
from core_model.training.optimizer import make_optimizer
from core_model.training.place_aux import place_heads_for
from core_model.training.step import set_region_encoder_frozen
from core_model.training.text_init import apply_text_init
from core_model.training.train_config import TrainConfig


def swap_pairs(ds: MLUFIDataset) -> tuple[list[int], list[int]]:
    """Indices of the swapped negatives and of their positives, in the same order."""
    negatives = [i for i, s in enumerate(ds.samples) if s.info.get("place_swapped")]
    positive = {s.pair: i for i, s in enumerate(ds.samples) if s.label == 1}
    return negatives, [positive[ds.samples[i].pair] for i in negatives]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", default="data/demo/tabletop")
    p.add_argument("--place-aux", type=float, default=0.0)
    p.add_argument("--fresh", action="store_true")
    p.add_argument("--lr", type=float, default=2e-4)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--pairs", type=int, default=32, help="swapped pairs per batch")
    p.add_argument("--log-every", type=int, default=50)
    p.add_argument("--eval-every", type=int, default=200)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    model, tokenizer, _ = load_checkpoint(args.checkpoint)
    if args.fresh:
        torch.manual_seed(0)
        fresh = build_model(model.config)
        apply_text_init(fresh, tokenizer)
        fresh.region_encoder.load_state_dict(model.region_encoder.state_dict())
        model = fresh
    splits = {split: MLUFIDataset(args.data, split, model.config, tokenizer, size=None,
                                  place_swaps=1.0, progress=False) for split in ("train", "test")}
    for ds in splits.values():
        ds.encode_regions(model.region_encoder)
    train_neg, train_pos = swap_pairs(splits["train"])
    test_neg, test_pos = swap_pairs(splits["test"])
    heads, labels = place_heads_for(splits["train"], model.config.hidden_size)
    set_region_encoder_frozen(model, True)
    optimizer = make_optimizer(model, TrainConfig(lr=args.lr))
    optimizer.add_param_group({"params": list(heads.parameters()), "weight_decay": 0.0})
    print(f"{len(train_neg)} swapped training pairs, {len(test_neg)} held out; place aux "
          f"{args.place_aux}, lr {args.lr}{', fresh transformer' if args.fresh else ''}")

    rng = np.random.default_rng(0)
    history: list[tuple[float, float]] = []
    started = time.time()
    for step in range(1, args.steps + 1):
        pick = rng.choice(len(train_neg), args.pairs, replace=False)
        idx = [train_neg[k] for k in pick] + [train_pos[k] for k in pick]
        batch = splits["train"].collate(idx)
        model.train()
        model.region_encoder.eval()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(batch, output_hidden=True)
            target = torch.from_numpy(labels[idx])
            place = heads.loss(out.hidden[:, batch.layout.target], target)
        optimizer.zero_grad(set_to_none=True)
        (out.loss + args.place_aux * place).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 2.0)
        optimizer.step()
        history.append((float(out.loss.detach()), float(place.detach())))
        if step % args.log_every == 0:
            match, aux = np.mean(history[-args.log_every:], axis=0)
            print(f"step {step}: match loss {match:.3f}, place loss {aux:.3f} "
                  f"({time.time() - started:.0f} s)", flush=True)
        if step % args.eval_every == 0:
            probs = predict(model, splits["test"])
            neg, pos = probs[test_neg], probs[test_pos]
            print(f"  held out: swapped rejected {np.mean(neg < 0.5):.3f}, as written accepted "
                  f"{np.mean(pos > 0.5):.3f}, ranked above its swap {np.mean(pos > neg):.3f}",
                  flush=True)


if __name__ == "__main__":
    main()
