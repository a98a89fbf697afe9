"""The mean of several checkpoints' weights (float64 sum, stored in the weights' dtype).

usage: python average.py OUT_DIR CHECKPOINT_DIR...: OUT_DIR gets model.safetensors and the last one's config.json and
tokenizer.model, so `gato eval --checkpoint OUT_DIR` reads it."""
import shutil, sys
from pathlib import Path
import torch
from safetensors.torch import load_file, save_file
out = Path(sys.argv[1]); ckpts = [Path(p) for p in sys.argv[2:]]
out.mkdir(parents=True, exist_ok=True)
acc = None
for c in ckpts:
    sd = load_file(c / "model.safetensors")
    if acc is None:
        acc = {k: v.double().clone() for k, v in sd.items()}
    else:
        for k, v in sd.items(): acc[k] += v.double()
avg = {k: (v / len(ckpts)).to(sd[k].dtype) for k, v in acc.items()}
save_file(avg, out / "model.safetensors")
for f in ("config.json", "tokenizer.model"):
    if (ckpts[-1] / f).exists(): shutil.copy(ckpts[-1] / f, out / f)
print("averaged", len(ckpts), "->", out)
