"""Peak memory of `tdu record` against the number of samples it records: flat means nothing
accumulates per sample.

Runs the real command (`--only all`, shipped demo model) once per sample count, each in its own
process, and reads the process's peak RSS from wait4(); also the throughput. `--glibc-default`
adds the same runs with glibc's default malloc policy (core_model/runtime/allocator.py switched off).

    tdu synth --domain tabletop --out /tmp/bench-synth --images 60 --seed 0 \
        --split-fractions 0,0,1 --quiet
    python bench/bench_record_memory.py --data /tmp/bench-synth --samples 50,400 --glibc-default
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from core_model.model.paths import BUNDLED_DEMO

TDU = "import sys; from core_model.cli import main; sys.exit(main(sys.argv[1:]))"
TDU_GLIBC_DEFAULT = "import core_model.runtime.allocator as a; a.return_freed_memory = lambda: False; " + TDU


def record(data: Path, samples: int, out: Path, glibc_default: bool) -> tuple[float, float]:
    """(peak RSS in MB, seconds) of one `tdu record` run."""
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", TDU_GLIBC_DEFAULT if glibc_default else TDU,
                             "record", "--checkpoint", str(BUNDLED_DEMO), "--data", str(data),
                             "--split", "test", "--size", str(samples), "--only", "all",
                             "--quiet", "-o", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(proc.stderr.read().decode())
    return usage.ru_maxrss / 1024, time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--samples", default="50,400")
    ap.add_argument("--glibc-default", action="store_true")
    args = ap.parse_args()
    print("| malloc policy | samples | peak RSS, MB | seconds | samples/s |\n|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for glibc_default in (False, True) if args.glibc_default else (False,):
            for n in (int(v) for v in args.samples.split(",")):
                rss, seconds = record(args.data, n, Path(tmp) / f"{n}.rrd", glibc_default)
                policy = "glibc default" if glibc_default else "tdu (allocator.py)"
                print(f"| {policy} | {n} | {rss:.0f} | {seconds:.1f} | {n / seconds:.1f} |",
                      flush=True)


if __name__ == "__main__":
    main()
