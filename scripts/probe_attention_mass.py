"""Where the target token looks: each head's attention mass on what a relation compares.

For samples of a split whose relation compares the candidate with other objects (the anchors
of "next to the blue can", the look-alikes of an extreme; `attention_labels` in
core_model/training/attention_aux.py, which `tdu train --attention-aux` trains on), the mean
attention of the target token, per layer and head, on those objects' regions and on all
regions. Chance is the compared regions' share of the regions times the second figure. A
model with a pointer (`--set pointer=D`), which that loss then supervises instead, gets a row
for the pointer too.

With --look-alikes, the other rows instead: positives that loss does not supervise whose target
has a look-alike (same kind and colour) in the scene, and the mass on the look-alikes' regions.
That is where the attention loss moved a head it was not asked to move, and where
--attention-hold keeps it (docs/experiment-log.md).

    python scripts/probe_attention_mass.py --checkpoint CK [--checkpoint CK2] --data D
        [--split validation] [--samples 512] [--look-alikes] [--domain room]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
import torch.nn.functional as F

from core_model.data.dataset import MLUFIDataset, split_for_checkpoint
from core_model.data.samples import object_looks, region_owners
from core_model.model.checkpoint import load_checkpoint, read_meta, resolve_checkpoint
from core_model.training.attention_aux import attention_labels


def compared_rows(dataset: MLUFIDataset) -> tuple[np.ndarray, np.ndarray]:
    """(rows the attention loss supervises, [rows, K] their compared context slots)."""
    labels = attention_labels(dataset)
    rows = np.flatnonzero(labels[:, 0])
    return rows, labels[rows, 1:]


def lookalike_rows(dataset: MLUFIDataset) -> tuple[np.ndarray, np.ndarray]:
    """(positives the attention loss does not supervise whose target has a look-alike,
    [rows, K] the context slots on the look-alikes)."""
    supervised = attention_labels(dataset)[:, 0] > 0
    width = max(len(c) for c in dataset.context_slots.values())
    looks = {name: object_looks(record) for name, record in dataset.records.items()}
    owners = {name: region_owners(dataset.records[name], r.boxes)[dataset.context_slots[name]]
              for name, r in dataset.regions.items()}
    rows, on = [], []
    for i, s in enumerate(dataset.samples):
        if supervised[i] or not s.label or s.info.get("absent"):
            continue
        mine = looks[s.image_file]
        target = dataset.object_positions(s.image_file)[s.object_index]
        alike = [o for o, look in enumerate(mine) if o != target and look == mine[target]]
        if not alike or mine[target][0] is None:
            continue
        slots = np.isin(owners[s.image_file], alike)
        rows.append(i)
        on.append(np.pad(slots, (0, width - len(slots))))
    return np.array(rows, dtype=np.int64), np.array(on, dtype=np.int8).reshape(len(rows), width)


@torch.no_grad()
def attention_mass(checkpoint: str, data: str, split: str, samples: int, look_alikes: bool,
                   domain: str | None) -> tuple[np.ndarray, np.ndarray, float, int, int]:
    """([rows, heads] mass on the compared (or look-alike) regions, [rows, heads] mass on all
    regions, those regions' mean share of the context, samples read, layers). Rows: the layers,
    then the pointer's (in the first column) where the model has one."""
    model, tokenizer, _ = load_checkpoint(checkpoint)
    dataset = split_for_checkpoint(data, split, model.config, tokenizer,
                                   read_meta(resolve_checkpoint(checkpoint)), size=None,
                                   progress=False)
    rows, marks = (lookalike_rows if look_alikes else compared_rows)(dataset)
    if domain is not None:
        keep = [dataset.records[dataset.samples[i].image_file].extra.get("domain") == domain
                for i in rows]
        rows, marks = rows[keep], marks[keep]
    if len(rows) == 0:
        raise SystemExit(f"{data} {split}: no sample to probe")
    pick = np.sort(np.random.default_rng(0).choice(len(rows), min(samples, len(rows)),
                                                   replace=False))
    rows, marks = rows[pick], marks[pick]
    on_sum = all_sum = 0.0
    share = []
    for chunk in np.array_split(np.arange(len(rows)), max(1, len(rows) // 32)):
        batch = dataset.collate(list(rows[chunk]))
        out = model(batch, output_attentions=True)
        layout = batch.layout
        on = torch.from_numpy(marks[chunk, :layout.num_regions]).float()
        maps = torch.stack([a[:, :, layout.target, layout.context] for a in out.attentions], 1)
        if out.pointer is not None:
            pointer = F.pad(out.pointer[:, None, None], (0, 0, 0, maps.shape[2] - 1))
            maps = torch.cat([maps, pointer], 1)
        on_sum = on_sum + (maps * on[:, None, None]).sum(-1).sum(0).numpy()
        all_sum = all_sum + maps.sum(-1).sum(0).numpy()
        share += (on.sum(1) / batch.context_mask.sum(1)).tolist()
    return (on_sum / len(rows), all_sum / len(rows), float(np.mean(share)), len(rows),
            len(model.layers))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="validation")
    p.add_argument("--samples", type=int, default=512)
    p.add_argument("--look-alikes", action="store_true", help="the unsupervised positives "
                   "with a look-alike, and the mass on the look-alikes")
    p.add_argument("--domain", help="only this domain's images (tabletop, room)")
    args = p.parse_args()
    torch.set_num_threads(1)
    for checkpoint in args.checkpoint:
        on, every, share, n, layers = attention_mass(checkpoint, args.data, args.split, args.samples,
                                             args.look_alikes, args.domain)
        what = "look-alike" if args.look_alikes else "compared"
        print(f"{checkpoint}: {n} samples; the {what} regions are {share:.1%} of the context")
        print(f"| layer | head | on the {what} regions | on all regions |")
        print("|---|---|---|---|")
        for layer in range(on.shape[0]):
            for head in range(on.shape[1] if layer < layers else 1):
                name = (layer, head) if layer < layers else ("pointer", "")
                print(f"| {name[0]} | {name[1]} | {on[layer, head]:.3f} | "
                      f"{every[layer, head]:.3f} |")
        print()


if __name__ == "__main__":
    main()
