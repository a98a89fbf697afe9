"""Loader for the COCO captions layout (Chen et al. 2015; paper §3.2 trains on COCO captions).

Reads ``annotations/captions_<split>.json`` (``images: [{id, file_name, height, width}]``,
``annotations: [{image_id, caption}]``) plus the image directory, and yields one
:class:`~gato.vl.store.ImageTextExample` per image holding all of its captions as references.

**Size policy:** an image is scaled (aspect kept, Pillow bicubic) so that its longer side is ``max_side`` (a
multiple of 16; never upscaled unless ``upscale``), then padded bottom/right with pixel value 128 to multiples
of 16 -- the same padding :mod:`gato.tokenizers.images` applies, so stored images patchify with no further
padding. The COCO data itself cannot be downloaded here; the loader is tested on files the tests write.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from PIL import Image

from gato.tokenizers.constants import PATCH_SIZE
from gato.tokenizers.images import padded_size
from gato.vl.store import ImageTextExample, write_examples

LICENCE = "COCO annotations CC BY 4.0; images under their Flickr licences (see the COCO terms of use)."


def fit_image(image: Image.Image, max_side: int = 224, *, upscale: bool = False) -> tuple[np.ndarray, tuple]:
    """RGB uint8 array of ``image`` scaled and padded per the module's size policy, and its content (h, w)."""
    if max_side < PATCH_SIZE or max_side % PATCH_SIZE:
        raise ValueError(f"max_side must be a positive multiple of {PATCH_SIZE}, got {max_side}")
    img = image.convert("RGB")
    w, h = img.size
    scale = max_side / max(w, h)
    if scale < 1.0 or upscale:
        w, h = max(1, round(w * scale)), max(1, round(h * scale))
        img = img.resize((w, h), Image.Resampling.BICUBIC)
    arr = np.asarray(img, np.uint8)
    ph, pw = padded_size(h, w)
    out = np.full((ph, pw, 3), 128, np.uint8)
    out[:h, :w] = arr
    return out, (h, w)


def read_coco_captions(annotations_json) -> list[dict]:
    """Images of a captions file, each ``{id, file_name, height, width, captions}`` in file order.

    Raises ``ValueError`` naming the missing key or an annotation whose ``image_id`` is not an image."""
    data = json.loads(Path(annotations_json).read_text())
    for key in ("images", "annotations"):
        if key not in data:
            raise ValueError(f"{annotations_json}: missing top-level key {key!r} (COCO captions layout)")
    caps: dict[int, list[str]] = defaultdict(list)
    for k, a in enumerate(data["annotations"]):
        if "image_id" not in a or "caption" not in a:
            raise ValueError(f"{annotations_json}: annotation {k} lacks 'image_id' or 'caption'")
        caps[a["image_id"]].append(" ".join(str(a["caption"]).split()))
    images = []
    for k, im in enumerate(data["images"]):
        if "id" not in im or "file_name" not in im:
            raise ValueError(f"{annotations_json}: image {k} lacks 'id' or 'file_name'")
        images.append({**im, "captions": caps.pop(im["id"], [])})
    if caps:
        raise ValueError(f"{annotations_json}: annotations refer to unknown image ids {sorted(caps)[:5]}")
    return images


def load_coco_captions(
    annotations_json,
    image_dir,
    *,
    max_side: int = 224,
    upscale: bool = False,
    limit: int | None = None,
    skip_missing: bool = False,
) -> list[ImageTextExample]:
    """Examples of a COCO captions file (images without captions are left out). A missing image file raises
    ``FileNotFoundError`` unless ``skip_missing``; ``meta`` keeps the file name, COCO id and sizes."""
    image_dir = Path(image_dir)
    out = []
    for im in read_coco_captions(annotations_json):
        if limit is not None and len(out) >= limit:
            break
        if not im["captions"]:
            continue
        path = image_dir / im["file_name"]
        if not path.is_file():
            if skip_missing:
                continue
            raise FileNotFoundError(f"COCO image {im['file_name']!r} (id {im['id']}) not found in {image_dir}")
        with Image.open(path) as pil:
            orig = (pil.height, pil.width)
            arr, content = fit_image(pil, max_side, upscale=upscale)
        meta = {
            "coco_id": im["id"],
            "file_name": im["file_name"],
            "original_hw": list(orig),
            "content_hw": list(content),
        }
        out.append(ImageTextExample(int(im["id"]), arr, im["captions"], meta=meta))
    return out


def build_coco_captions(
    out_dir,
    train: tuple,
    heldout: tuple,
    *,
    task_id: str = "vision/coco-captions",
    max_side: int = 224,
    limit: int | None = None,
) -> Path:
    """Write a COCO-layout dataset as an ``image-text`` task: ``train`` and ``heldout`` are
    ``(annotations_json, image_dir)`` pairs (e.g. ``captions_train2017.json`` / ``captions_val2017.json``)."""
    splits = {
        name: load_coco_captions(js, d, max_side=max_side, limit=limit)
        for name, (js, d) in (("train", train), ("heldout", heldout))
    }
    extra = {
        "licence": LICENCE,
        "source": {"train": [str(p) for p in train], "heldout": [str(p) for p in heldout]},
        "max_side": max_side,
    }
    return write_examples(out_dir, task_id, "captions", splits, extra)
