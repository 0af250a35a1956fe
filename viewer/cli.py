"""`tdu-viewer`: open a scene in the browser and see what the model makes of an instruction."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tdu-viewer", description="Interactive debugger for Target-dependent UNITER: type "
        "an instruction, see p(target) on every candidate box and the attention behind it.")
    p.add_argument("--image", type=Path, help="scene image (PNG/JPEG); default: the bundled "
                   "example scene")
    p.add_argument("--regions", type=Path, help="JSON with 'boxes' [[x1,y1,x2,y2], ...], "
                   "optional 'features' (.npz path) and 'instructions'; default: proposed boxes")
    p.add_argument("--checkpoint", type=Path, help="checkpoint folder; default: the shipped "
                   "demo model ($TDU_CHECKPOINT overrides it)")
    p.add_argument("--dtype", choices=("float32", "bfloat16"), default="float32",
                   help="bfloat16 scores the paper-size model 2-3x faster on CPUs with bf16 "
                   "units; probabilities move by about 1e-3 (docs/benchmarks.md)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads for scoring (default 1: on a busy CPU two threads made "
                   "each update 20x slower, see docs/benchmarks.md)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default "
                   "127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    torch.set_num_threads(max(1, args.threads))
    from core_model import Scorer
    from core_model.checkpoint import CheckpointError
    from core_model.scene import SceneError

    from .app import PortTaken, StartScene, ViewerApp
    from .regions import scene_from_files

    if args.regions is not None and args.image is None:
        print("tdu-viewer: --regions needs --image (the boxes are in that image's pixels)",
              file=sys.stderr)
        return 2
    try:
        dtype = getattr(torch, args.dtype)
        scorer = (Scorer.from_checkpoint(args.checkpoint, dtype=dtype) if args.checkpoint
                  else Scorer.default(dtype=dtype))
        scene, examples = scene_from_files(args.image, args.regions)
        name = args.image.name if args.image else "example scene"
        app = ViewerApp(scorer, StartScene(scene, name, examples), host=args.host,
                        port=args.port)
    except (CheckpointError, SceneError, PortTaken, OSError) as exc:
        print(f"tdu-viewer: {exc}", file=sys.stderr)
        return 2
    if args.host not in LOCAL_HOSTS:
        print(f"WARNING: listening on {args.host}: anyone who can reach this machine on that "
              f"network can use the viewer and upload images to it.", file=sys.stderr)
    print(f"tdu-viewer: serving {name} ({len(scene)} regions) at {app.url}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
