"""Where the target token looks: each head's attention mass on what a relation compares.

For samples of a split whose relation compares the candidate with other objects (the anchors
of "next to the blue can", the look-alikes of an extreme; `attention_labels` in
core_model/training/attention_aux.py, which `tdu train --attention-aux` trains on), the mean
attention of the target token, per layer and head, on those objects' regions and on all
regions. Chance is the compared regions' share of the regions times the second figure.

    python scripts/probe_attention_mass.py --checkpoint CK [--checkpoint CK2] --data D
        [--split validation] [--samples 512]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from core_model.data.dataset import split_for_checkpoint
from core_model.model.checkpoint import load_checkpoint, read_meta, resolve_checkpoint
from core_model.training.attention_aux import attention_labels


@torch.no_grad()
def attention_mass(checkpoint: str, data: str, split: str, samples: int
                   ) -> tuple[np.ndarray, np.ndarray, float, int]:
    """([layers, heads] mass on the compared regions, [layers, heads] mass on all regions, the
    compared regions' mean share of the context, samples read)."""
    model, tokenizer, _ = load_checkpoint(checkpoint)
    dataset = split_for_checkpoint(data, split, model.config, tokenizer,
                                   read_meta(resolve_checkpoint(checkpoint)), size=None,
                                   progress=False)
    labels = attention_labels(dataset)
    rows = np.flatnonzero(labels[:, 0])
    if len(rows) == 0:
        raise SystemExit(f"{data} {split}: no sample whose relation compares objects")
    rows = np.sort(np.random.default_rng(0).choice(rows, min(samples, len(rows)), replace=False))
    on_sum = all_sum = 0.0
    share = []
    for chunk in np.array_split(rows, max(1, len(rows) // 32)):
        batch = dataset.collate(list(chunk))
        out = model(batch, output_attentions=True)
        layout = batch.layout
        on = torch.from_numpy(labels[chunk, 1:1 + layout.num_regions]).float()
        maps = torch.stack([a[:, :, layout.target, layout.context] for a in out.attentions], 1)
        on_sum = on_sum + (maps * on[:, None, None]).sum(-1).sum(0).numpy()
        all_sum = all_sum + maps.sum(-1).sum(0).numpy()
        share += (on.sum(1) / batch.context_mask.sum(1)).tolist()
    return on_sum / len(rows), all_sum / len(rows), float(np.mean(share)), len(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="validation")
    p.add_argument("--samples", type=int, default=512)
    args = p.parse_args()
    torch.set_num_threads(1)
    for checkpoint in args.checkpoint:
        on, every, share, n = attention_mass(checkpoint, args.data, args.split, args.samples)
        print(f"{checkpoint}: {n} samples; the compared regions are {share:.1%} of the context")
        print("| layer | head | on the compared regions | on all regions |")
        print("|---|---|---|---|")
        for layer in range(on.shape[0]):
            for head in range(on.shape[1]):
                print(f"| {layer} | {head} | {on[layer, head]:.3f} | {every[layer, head]:.3f} |")
        print()


if __name__ == "__main__":
    main()
