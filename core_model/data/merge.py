"""Merge PFN-PIC-layout folders into one (e.g. tabletop + room for a single demo model).

Image files are renamed `<source name>-<file>` so names never collide, and hard-linked rather
than copied where the file system allows. Each split's lines keep their order, source by source.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from .formats import read_split
from .pfnpic import ANNOTATIONS, IMAGE_DIR, SPLITS


def merge_datasets(sources: list[str | Path], out: str | Path, overwrite: bool = False) -> dict:
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{out} is not empty; pass --overwrite to replace it")
        shutil.rmtree(out)
    (out / IMAGE_DIR).mkdir(parents=True)
    names = [Path(s).name for s in sources]
    if len(set(names)) != len(names):
        raise ValueError(f"source folders need distinct names to prefix images: {names}")
    components, counts = [], {split: 0 for split in SPLITS}
    lines: dict[str, list[str]] = {split: [] for split in SPLITS}
    for source, name in zip(map(Path, sources), names, strict=True):
        meta = source / "synth.json"
        domain = json.loads(meta.read_text()).get("domain") if meta.is_file() else "tabletop"
        components.append({"name": name, "domain": domain, "path": str(source)})
        for split in SPLITS:
            loaded = read_split(source, split, format="pfnpic")   # its lines are copied below
            if loaded.problems:
                raise ValueError(f"{source} {split}: {len(loaded.problems)} problems, e.g. "
                                 f"{loaded.problems[0]} (run `tdu data check {source}`)")
            files: dict[str, list[str]] = {}
            for record in loaded.records:
                new_name = f"{name}-{record.image_file}"
                link_or_copy(record.image_path, out / IMAGE_DIR / new_name)
                file, _, number = record.source.rpartition(":")
                if file not in files:
                    files[file] = (source / file).read_text().splitlines()
                raw = json.loads(files[file][int(number) - 1])
                raw["image_file"] = new_name
                raw.setdefault("domain", domain)
                lines[split].append(json.dumps(raw))
                counts[split] += 1
    for split, rows in lines.items():
        (out / ANNOTATIONS[split]).write_text("".join(r + "\n" for r in rows))
    summary = {"domain": "mixed", "components": components, "images": counts}
    (out / "synth.json").write_text(json.dumps(summary, indent=2))
    return summary


def link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
