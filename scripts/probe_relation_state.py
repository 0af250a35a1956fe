"""Does the target token's last state carry the relation an instruction names, and whether the
candidate stands in it? Linear probes, as `tdu train --relation-aux` trains its heads.

    python scripts/probe_relation_state.py --checkpoint core_model/demo_model

Takes the listwise training groups of a generated split (the target and its look-alikes among
the candidates), keeps the samples with a relation label (`relation_labels` in
core_model/training/relation_aux.py), computes the frozen model's last-layer state of the
target token for each, fits two linear probes on train samples and prints, on validation ones,
how often the named relation is read right and, per relation, the ROC AUC of "the candidate
stands in it" (0.5: not there; threshold-free, as most relations hold for few candidates). A model
that cannot carry both cannot match them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core_model.data.dataset import MLUFIDataset  # noqa: E402
from core_model.model.checkpoint import load_checkpoint  # noqa: E402
from core_model.training.relation_aux import RELATIONS, relation_labels  # noqa: E402


@torch.no_grad()
def target_states(model, tokenizer, data: str, split: str, count: int
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """[n, H] last-layer target-token states and [n, 1 + R] labels of up to `count` samples."""
    ds = MLUFIDataset(data, split, model.config, tokenizer, size=None, groups=8, progress=False)
    ds.encode_regions(model.region_encoder)
    labels = relation_labels(ds)
    labelled = np.flatnonzero((labels[:, 1:] >= 0).any(1))
    rng = np.random.default_rng(0)
    keep = np.sort(rng.choice(labelled, min(count, len(labelled)), replace=False))
    states = []
    for k in range(0, len(keep), 256):
        batch = ds.collate(keep[k:k + 256].tolist())
        states.append(model(batch, output_hidden=True).hidden[:, batch.layout.target].float())
    return torch.cat(states), torch.from_numpy(labels[keep])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", default="data/demo/tabletop")
    p.add_argument("--samples", type=int, default=12000, help="train samples for the probes")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model, tokenizer, _ = load_checkpoint(args.checkpoint)
    model.eval()
    started = time.time()
    train_x, train_y = target_states(model, tokenizer, args.data, "train", args.samples)
    test_x, test_y = target_states(model, tokenizer, args.data, "validation", args.samples // 3)
    named = torch.nn.Linear(train_x.shape[1], len(RELATIONS) + 1)
    own = torch.nn.Linear(train_x.shape[1], len(RELATIONS))
    optimizer = torch.optim.Adam([*named.parameters(), *own.parameters()], lr=3e-3)
    known_named, known_own = train_y[:, 0] >= 0, train_y[:, 1:] >= 0
    for _ in range(600):
        loss = (F.cross_entropy(named(train_x[known_named]), train_y[known_named, 0])
                + F.binary_cross_entropy_with_logits(own(train_x)[known_own],
                                                     train_y[:, 1:][known_own].float()))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    print(f"{args.checkpoint}: {len(train_x)} train and {len(test_x)} validation samples "
          f"({time.time() - started:.0f} s)")
    with torch.no_grad():
        read = (named(test_x).argmax(1) == test_y[:, 0]).float().mean()
        majority = torch.bincount(test_y[:, 0]).max() / len(test_y)
        print(f"named relation read right: {100 * read:.1f} % (the commonest class: "
              f"{100 * majority:.1f} %)")
        scores = own(test_x)
        print("| relation | samples | share true | AUC |\n|---|---|---|---|")
        for r, name in enumerate(RELATIONS):
            known = test_y[:, 1 + r] >= 0
            truth = test_y[known, 1 + r].bool()
            print(f"| {name} | {int(known.sum())} | {truth.float().mean():.2f} | "
                  f"{auc(scores[known, r], truth):.3f} |")


def auc(scores: torch.Tensor, truth: torch.Tensor) -> float:
    """The chance that a random true sample scores above a random false one."""
    ranks = torch.empty(len(scores))
    ranks[scores.argsort()] = torch.arange(1, len(scores) + 1, dtype=torch.float32)
    positives, negatives = int(truth.sum()), int((~truth).sum())
    if not positives or not negatives:
        return float("nan")
    return float((ranks[truth].sum() - positives * (positives + 1) / 2) / (positives * negatives))


if __name__ == "__main__":
    main()
