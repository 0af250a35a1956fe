"""The `tdu` command. Subcommands live next to the code they run and are imported on use.

core_model's own subcommands are listed here. Another package adds one through the
`tdu.commands` entry-point group (recordings does, in pyproject.toml), so core_model never
names a package that depends on it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from importlib.metadata import entry_points

# name -> (module, help). Each module has add_arguments(parser) and run(args) -> int | None.
COMMANDS: dict[str, tuple[str, str]] = {
    "info": ("core_model.cli.info", "versions, the tokenizer in use, where checkpoints are found"),
    "synth": ("core_model.cli.synth", "write a synthetic PFN-PIC-like or WRS-like benchmark"),
    "data": ("core_model.cli.data", "check a dataset folder: counts per split, every problem"),
    "features": ("core_model.cli.features", "a vision backbone's region features of a data "
                 "folder, one .npz per image (for --features)"),
    "train": ("core_model.cli.train", "fine-tune with the paper's recipe (Table I)"),
    "eval": ("core_model.cli.eval", "accuracy, confusion matrix, accuracy by instruction kind"),
    "compare": ("core_model.cli.compare", "two models on the same samples: paired McNemar test"),
    "pretrain": ("core_model.cli.pretrain", "UNITER pretraining: MLM, MRM, ITM + OT alignment"),
    "experiment": ("core_model.cli.experiment", "Table II: baselines and ablations, several seeds"),
}
PLUGIN_GROUP = "tdu.commands"


def commands() -> dict[str, tuple[str, str]]:
    """COMMANDS plus the registered ones (each module's HELP is its help line)."""
    found = dict(COMMANDS)
    for point in entry_points(group=PLUGIN_GROUP):
        if point.name not in found:
            found[point.name] = (point.value, importlib.import_module(point.value).HELP)
    return found


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tdu", description="Target-dependent UNITER: train, evaluate and debug a model that "
        "finds the object a fetch instruction refers to. The viewer is `tdu-viewer`.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in commands().items():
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

    from ..model.checkpoint import CheckpointError
    from ..runtime.allocator import return_freed_memory
    from ..runtime.threads import choose_threads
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


