"""The `tdu` command. Subcommands live next to the code they run and are imported on use."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# name -> (module, help). Each module has add_arguments(parser) and run(args) -> int | None.
COMMANDS: dict[str, tuple[str, str]] = {
    "info": ("core_model.cli_info", "versions, the tokenizer in use, where checkpoints are found"),
    "synth": ("core_model.cli_synth", "write a synthetic PFN-PIC-like or WRS-like benchmark"),
    "data": ("core_model.cli_data", "check a dataset folder: counts per split, every problem"),
    "features": ("core_model.cli_features", "a vision backbone's region features of a data "
                 "folder, one .npz per image (for --features)"),
    "train": ("core_model.cli_train", "fine-tune with the paper's recipe (Table I)"),
    "eval": ("core_model.cli_eval", "accuracy, confusion matrix, accuracy by instruction kind"),
    "compare": ("core_model.cli_compare", "two models on the same samples: paired McNemar test"),
    "pretrain": ("core_model.cli_pretrain", "UNITER pretraining: MLM, MRM, ITM + OT alignment"),
    "experiment": ("core_model.cli_experiment", "Table II: baselines and ablations, several seeds"),
    "record": ("recordings.cli_record", "a Rerun recording of the failures on a split"),
    "labels": ("recordings.cli_labels", "Table III from a label store; export the labels"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tdu", description="Target-dependent UNITER: train, evaluate and debug a model that "
        "finds the object a fetch instruction refers to. The viewer is `tdu-viewer`.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    import torch

    from .allocator import return_freed_memory
    from .checkpoint import CheckpointError
    from .threads import choose_threads
    return_freed_memory()   # record and eval score scene after scene: see allocator.py
    torch.set_num_threads(choose_threads()[0])   # a command's --threads overrides it
    try:
        return importlib.import_module(args._module).run(args) or 0
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader left (`tdu compare A B | head`): nothing is wrong with the input
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (ValueError, CheckpointError, OSError) as error:
        # bad input (data, checkpoints, files) is the user's to fix: say what, not where
        if os.environ.get("TDU_TRACEBACK"):
            raise
        print(f"tdu {args.command}: error: {error}\n(set TDU_TRACEBACK=1 for the traceback)",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
