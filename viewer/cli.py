"""`tdu-viewer`: open a scene in the browser and see what the model makes of an instruction
(interactive mode), or step through a split's predictions and label the failures (--data)."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .app import PageApp

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def build_parser() -> argparse.ArgumentParser:
    from core_model.runtime.precision import add_dtype_argument

    p = argparse.ArgumentParser(
        prog="tdu-viewer", description="Interactive debugger for Target-dependent UNITER: type "
        "an instruction, see p(target) on every candidate box and the attention behind it.",
        epilog="Dataset mode keys (not while a text field has focus: press Tab or click "
        "outside it first): N next, P previous; with --labels, 1-5 choose ER, AE, OOV, IVI, OCE and "
        "Enter saves. Nothing is saved until Save or Enter; the suggested category is only "
        "preselected.")
    p.add_argument("--image", type=Path, help="scene image (PNG/JPEG); default: the bundled "
                   "example scene")
    p.add_argument("--regions", type=Path, help="JSON with 'boxes' [[x1,y1,x2,y2], ...], "
                   "optional 'features' (.npz path) and 'instructions'; default: proposed boxes")
    p.add_argument("--checkpoint", type=Path, help="checkpoint folder, or a run folder (its "
                   "best/); default: the shipped demo model ($TDU_CHECKPOINT overrides it)")
    p.add_argument("--backbone", type=Path, help="the local vision model a backbone checkpoint "
                   "was trained on (a Hugging Face folder)")
    d = p.add_argument_group("dataset mode", "step through a split's predictions: target box "
                             "green, scored candidate blue, filtered by confusion cell")
    d.add_argument("--data", type=Path, help="dataset folder (as for tdu eval); opens dataset "
                   "mode")
    d.add_argument("--split", default="test", choices=["train", "validation", "test"])
    d.add_argument("--predictions", type=Path, help="a `tdu eval` predictions file of this "
                   "checkpoint; default: compute them on start")
    d.add_argument("--size", default="paper", help="samples when computing predictions: paper, "
                   "all or a count (as tdu eval)")
    d.add_argument("--data-seed", type=int, default=None, help="seed of the simulated detector "
                   "(default: the checkpoint's training one)")
    d.add_argument("--features", type=Path, help="folder of per-image .npz region features")
    d.add_argument("--failures", action="store_true", help="show only failures (FP and FN)")
    d.add_argument("--labels", type=Path, help="label store (.sqlite, created if missing): "
                   "label each failure with ER/AE/OOV/IVI/OCE; needs --failures")
    d.add_argument("--compare", type=Path, metavar="CHECKPOINT_B", help="a second checkpoint "
                   "(or run folder): compare mode, --checkpoint as A against it, filtered by "
                   "which of the two gets a sample right (as tdu compare counts them)")
    d.add_argument("--compare-predictions", type=Path, help="a `tdu eval` predictions file of "
                   "the --compare checkpoint; default: compute them on start")
    add_dtype_argument(p, help="auto (default): bfloat16 where the CPU has native bf16 (AMX, "
                       "AVX512-BF16), where it scores the paper-size model 2-3x faster, else "
                       "float32 (emulated bf16 is 8-9x slower); probabilities move by about "
                       "1e-3 (docs/benchmarks.md)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads per scoring worker; the viewer runs one worker per free "
                   "core (default 1: on a busy CPU two threads made each update 20x slower, "
                   "see docs/benchmarks.md)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default "
                   "127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--no-token", action="store_true",
                   help="serve without the URL's token (any local program, and any web page "
                   "served from this address, can then use the viewer)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    from core_model.runtime.allocator import return_freed_memory

    return_freed_memory()   # a viewer runs for hours: large temporaries must not pile up
    torch.set_num_threads(max(1, args.threads))
    from core_model import Scorer
    from core_model.data.scene import SceneError
    from core_model.model.backbone import BackboneError
    from core_model.model.checkpoint import CheckpointError
    from core_model.runtime.precision import resolve_dtype

    from .app import PortTaken, StartScene, ViewerApp
    from .regions import scene_from_files

    if args.data is not None:
        return serve_dataset(args)
    named = [f"--{n.replace('_', '-')}" for n in ("predictions", "failures", "labels", "compare",
                                                  "compare_predictions") if getattr(args, n)]
    if named:
        print(f"tdu-viewer: {' '.join(named)} belong to dataset mode: pass --data DIR",
              file=sys.stderr)
        return 2
    if args.regions is not None and args.image is None:
        print("tdu-viewer: --regions needs --image (the boxes are in that image's pixels)",
              file=sys.stderr)
        return 2
    try:
        dtype = resolve_dtype(args.dtype)
        scorer = (Scorer.from_checkpoint(args.checkpoint, dtype=dtype, backbone=args.backbone)
                  if args.checkpoint else Scorer.default(dtype=dtype, backbone=args.backbone))
        scene, examples = scene_from_files(args.image, args.regions)
        name = args.image.name if args.image else "example scene"
        app = ViewerApp(scorer, StartScene(scene, name, examples), host=args.host,
                        port=args.port, require_token=not args.no_token)
    except (CheckpointError, SceneError, BackboneError, PortTaken, OSError) as exc:
        print(f"tdu-viewer: {exc}", file=sys.stderr)
        return 2
    return serve(app, args.host, f"{name} ({len(scene)} regions)")


def serve_dataset(args: argparse.Namespace) -> int:
    """Dataset mode: load the split and predictions once, then serve a page per tab."""

    from core_model import Scorer
    from core_model.data.dataset import DataConfigError
    from core_model.data.scene import SceneError
    from core_model.model.backbone import BackboneError
    from core_model.model.checkpoint import CheckpointError, resolve_checkpoint
    from core_model.model.paths import default_checkpoint
    from core_model.runtime.precision import resolve_dtype
    from recordings.labels import LabelStore, LabelStoreError
    from recordings.source import SourceError

    from .app import PortTaken, check_port_free
    from .browse import BrowseError
    from .dataset_mode import DatasetApp
    from .samples import DataSource

    if args.image is not None or args.regions is not None:
        print("tdu-viewer: --image/--regions belong to interactive mode; --data opens dataset "
              "mode", file=sys.stderr)
        return 2
    if args.size not in ("paper", "all") and not args.size.isdigit():
        print(f"tdu-viewer: --size is paper, all or a count, not {args.size!r}", file=sys.stderr)
        return 2
    if args.compare_predictions is not None and args.compare is None:
        print("tdu-viewer: --compare-predictions are the --compare checkpoint's: pass --compare "
              "CHECKPOINT_B with it", file=sys.stderr)
        return 2
    if args.compare is not None:
        if args.failures or args.labels:
            print("tdu-viewer: --compare filters by comparison cell and labels nothing: drop "
                  "--failures and --labels", file=sys.stderr)
            return 2
        return serve_compare(args)
    if args.labels is not None and not args.failures:
        print("tdu-viewer: --labels labels failures: pass --failures with it", file=sys.stderr)
        return 2
    try:
        check_port_free(args.host, args.port)
        # the folder itself: RUN and RUN/best name the same label keys
        checkpoint = resolve_checkpoint(args.checkpoint or default_checkpoint())
        scorer = Scorer.from_checkpoint(checkpoint, dtype=resolve_dtype(args.dtype),
                                        backbone=args.backbone)
        labels = LabelStore(args.labels) if args.labels else None
        source = DataSource.open(scorer, checkpoint, args.data, args.split,
                                 predictions=args.predictions,
                                 size=None if args.size == "all" else args.size,
                                 data_seed=args.data_seed, features=args.features)
        app = DatasetApp(source, failures=args.failures, labels=labels, host=args.host,
                         port=args.port, require_token=not args.no_token)
    except (CheckpointError, DataConfigError, SceneError, SourceError, LabelStoreError,
            BrowseError, BackboneError, PortTaken, OSError) as exc:
        print(f"tdu-viewer: {exc}", file=sys.stderr)
        return 2
    made_by = {str(Path(r.checkpoint).resolve()) for r in source.predictions
               if r.checkpoint} - {str(checkpoint.resolve())}
    if args.predictions and made_by:
        print(f"warning: {args.predictions} was made with checkpoint {min(made_by)}, this page "
              f"scores with {checkpoint}: it flags samples whose p differs", file=sys.stderr)
    what = "failures" if args.failures else "predictions"
    shown = sum(r.is_failure for r in source.predictions) if args.failures \
        else len(source.predictions)
    return serve(app, args.host, f"{args.split} of {args.data}: {shown} {what}"
                 + (f", labels in {args.labels}" if labels else ""),
                 "see the samples and write labels" if labels else "see the samples")


def serve_compare(args: argparse.Namespace) -> int:
    """Compare mode: both checkpoints' splits and predictions, paired once, a page per tab."""
    from core_model import Scorer
    from core_model.data.dataset import DataConfigError
    from core_model.data.scene import SceneError
    from core_model.model.backbone import BackboneError
    from core_model.model.checkpoint import CheckpointError, resolve_checkpoint
    from core_model.model.paths import default_checkpoint
    from core_model.runtime.precision import resolve_dtype
    from core_model.scoring.compare import Comparison
    from recordings.source import SourceError

    from .app import PortTaken, check_port_free
    from .browse import BrowseError
    from .compare_mode import CompareApp
    from .samples import DataSource

    try:
        check_port_free(args.host, args.port)
        dtype = resolve_dtype(args.dtype)
        sources = []
        for named, predictions in ((args.checkpoint or default_checkpoint(), args.predictions),
                                   (args.compare, args.compare_predictions)):
            checkpoint = resolve_checkpoint(named)
            scorer = Scorer.from_checkpoint(checkpoint, dtype=dtype, backbone=args.backbone)
            sources.append(DataSource.open(scorer, checkpoint, args.data, args.split,
                                           predictions=predictions,
                                           size=None if args.size == "all" else args.size,
                                           data_seed=args.data_seed, features=args.features))
        try:
            comparison = Comparison.of(sources[0].predictions, sources[1].predictions)
        except ValueError as exc:
            raise SourceError(f"A ({sources[0].checkpoint}) and B ({sources[1].checkpoint}) "
                              f"cannot be compared: {exc}") from exc
        app = CompareApp((sources[0], sources[1]), comparison, host=args.host, port=args.port,
                         require_token=not args.no_token)
    except (CheckpointError, DataConfigError, SceneError, SourceError, BrowseError,
            BackboneError, PortTaken, OSError) as exc:
        print(f"tdu-viewer: {exc}", file=sys.stderr)
        return 2
    overall = comparison.overall
    return serve(app, args.host, f"{args.split} of {args.data}: {overall.n} samples of "
                 f"{sources[0].checkpoint} (A) against {sources[1].checkpoint} (B), McNemar "
                 f"p={overall.p:.3g}")


def serve(app: PageApp, host: str, what: str, power: str = "use the viewer and upload images to it"
          ) -> int:
    """Print where the page is and serve it until Ctrl-C or SIGTERM. The signals only append to
    a list, so no KeyboardInterrupt can land inside the server's shutdown; exit status 0. Not an
    Event: set() from a handler that lands while the main thread is inside wait() takes the
    event's own lock, held by that thread, and hangs (a rare CI failure on SIGTERM)."""
    if host not in LOCAL_HOSTS:
        print(f"WARNING: listening on {host}: anyone who can reach this machine on that "
              f"network and has the URL's token can {power}.", file=sys.stderr)
    if app.guard.token is None:
        print(f"WARNING: --no-token: any program on this machine, and any web page served from "
              f"{host}:{app.guard.port}, can {power}.", file=sys.stderr)
    received: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: received.append(signum))
    print(f"tdu-viewer: serving {what} at {app.url}", flush=True)
    while not received:
        time.sleep(0.5)  # so the exit comes at most half a second after the signal
    app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
