"""Does a checkpoint read the box an instruction names? Swap it and see whether p moves.

    python scripts/probe_place_words.py --checkpoint core_model/demo_model [--data DIR]

On every positive test sample whose instruction names the target's box ("in the upper left
box"), the same box is replaced by another one (`swap_place`, the same edit `tdu train
--place-swaps` trains on). A model that reads those words should then reject the target.
Then a linear probe: can the target token's vector, at the input and after the last layer,
tell which half of the image (left/right, top/bottom) the candidate is in?
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from core_model.data.dataset import MLUFIDataset, tokenize_all
from core_model.data.synth.grammar import swap_place
from core_model.model.checkpoint import load_checkpoint
from core_model.model.model import TargetDependentUniter
from core_model.scoring.evaluate import predict


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", default="data/demo/tabletop", help="generated tabletop data "
                   "(default data/demo/tabletop)")
    p.add_argument("--split", default="test")
    args = p.parse_args()
    model, tokenizer, meta = load_checkpoint(args.checkpoint)
    seed = meta.get("extra", {}).get("train_config", {}).get("data_seed", 0)
    ds = MLUFIDataset(args.data, args.split, model.config, tokenizer, size=None, seed=seed,
                      progress=False)
    probe = quadrant_probe(model, ds)
    rng = np.random.default_rng(0)
    chosen, swapped = [], []
    for i, s in enumerate(ds.samples):
        swap = swap_place(s.instruction, s.info, rng) if s.label else None
        if swap is not None:
            chosen.append(i)
            swapped.append(swap[0])
    before = predict(model, ds)[chosen]
    ids = tokenize_all(swapped, tokenizer, model.config.max_text_len, "swapped")
    ds.token_ids = list(ds.token_ids)
    for i, token_ids in zip(chosen, ids, strict=True):
        ds.token_ids[i] = token_ids
    after = predict(model, ds)[chosen]
    print(f"{args.checkpoint} on {args.data} {args.split}: {len(chosen)} targets named by their "
          f"box")
    print(f"  accepted (p > 0.5) as written:          {np.mean(before > 0.5):.3f}, mean p "
          f"{before.mean():.3f}")
    print(f"  accepted with another box named instead: {np.mean(after > 0.5):.3f}, mean p "
          f"{after.mean():.3f}")

    for where, accuracy in probe.items():
        print(f"  linear probe of the target token, {where}: right half {accuracy[0]:.3f}, "
              f"lower half {accuracy[1]:.3f} (held-out half of {len(ds)} samples)")


@torch.no_grad()
def quadrant_probe(model: TargetDependentUniter, ds: MLUFIDataset) -> dict[str, list[float]]:
    """Least-squares linear probe, fit on half the samples and scored on the other half."""
    vectors: dict[str, list[torch.Tensor]] = {"input": [], "last layer": []}
    halves = []
    for idx in ds.eval_batches(256):
        batch = ds.collate(idx)
        target = batch.layout.target
        vectors["input"].append(model.embed(batch)[0][:, target])
        vectors["last layer"].append(model.encode(batch).hidden[:, target])
        box = batch.region_loc[batch.target_index]
        halves.append(torch.stack([box[:, 0] + box[:, 2] > 1, box[:, 1] + box[:, 3] > 1], 1))
    y = torch.cat(halves).float()
    n = len(y) // 2
    out = {}
    for where, parts in vectors.items():
        x = torch.cat(parts)
        x = torch.cat([x, torch.ones(len(x), 1)], 1)
        w = torch.linalg.lstsq(x[:n], 2 * y[:n] - 1).solution
        out[where] = ((x[n:] @ w > 0).float() == y[n:]).float().mean(0).tolist()
    return out


if __name__ == "__main__":
    main()
