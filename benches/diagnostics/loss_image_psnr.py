#!/usr/bin/env python3
"""How clean are a run's loss images? A diagnostic for issue 22 (numpy and PIL, no allday
code): the PSNR of a training run's cached loss images (`<run>/denoised/`, in the order of
its `guard.csv`) and of the raw frames they were made from, against the renderer's clean
frames (`<condition>/clean/`), per condition, after resizing all three to the training size
(PIL's antialiased bilinear, as the loader downsamples a street rendered above that size).

usage: loss_image_psnr.py <run folder> <W>x<H>
"""
import csv
import pathlib
import sys

import numpy as np
from PIL import Image


def load(path, size):
    img = Image.open(path).convert("RGB")
    if img.size != size:
        img = img.resize(size, Image.BILINEAR)
    return np.asarray(img, np.float64) / 255.0


def psnr(a, b):
    return -10.0 * np.log10(((a - b) ** 2).mean())


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    run = pathlib.Path(sys.argv[1])
    size = tuple(int(v) for v in sys.argv[2].split("x"))
    rows = list(csv.DictReader(open(run / "denoised" / "guard.csv")))
    scores = {}
    for i, row in enumerate(rows):
        raw = pathlib.Path(row["file"])
        condition = raw.parent.parent.name
        truth = load(raw.parent.parent / "clean" / raw.name, size)
        loss = load(run / "denoised" / f"{i:06d}.png", size)
        scores.setdefault(condition, []).append((psnr(load(raw, size), truth), psnr(loss, truth)))
    for condition, s in sorted(scores.items()):
        raw_db, loss_db = np.array(s).T
        print(f"{condition}: {len(s)} frames at {size[0]}x{size[1]}, raw {raw_db.mean():.2f} dB, "
              f"loss images {loss_db.mean():.2f} dB (worst {loss_db.min():.2f})")


if __name__ == "__main__":
    main()
