"""Export a trained network to the engine's model directory (MODEL_SPEC.md section 5).

    python3 training/export.py RUN_DIR|CHECKPOINT.pt OUT_DIR [--dtype bf16|f16|f32]

The state dict is written as is: the reference model's parameter names are the spec's tensor
names, so there is no renaming step to get wrong. The written directory is loaded back and
checked against the spec's name list (schema 2: with ``sketch.view.*`` and, for deletion,
``embed.vertex.weight``) before this returns. A checkpoint of schema version 1 cannot be
exported as is: warm-start a schema 2 run from its model directory (``train.py --init-from``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import meshpad_model as mm  # noqa: E402

DTYPES = {"bf16": torch.bfloat16, "f16": torch.float16, "f32": torch.float32}


def export_model(model, out_dir, dtype=torch.bfloat16) -> Path:
    """Writes ``config.json`` + ``model.safetensors`` and verifies them by loading them back."""
    out = Path(out_dir)
    mm.save_model_dir(model, out, dtype)
    back = mm.load_model_dir(out)
    for name, p in model.state_dict().items():
        q = back.state_dict()[name]
        if q.shape != p.shape or not torch.equal(q, p.detach().cpu().to(dtype)):
            raise RuntimeError(f"export round trip changed {name}")
    return out


def load_checkpoint_model(path) -> mm._Backbone:
    """The network stored in ``checkpoint.pt`` (or ``RUN_DIR/checkpoint.pt``)."""
    p = Path(path)
    if p.is_dir():
        p = p / "checkpoint.pt"
    ckpt = torch.load(p, map_location="cpu", weights_only=False)
    version = ckpt["config"].get("schema_version")
    if version != mm.SCHEMA_VERSION:
        raise ValueError(f"{p}: schema_version {version}, this code writes {mm.SCHEMA_VERSION}; "
                         f"export it with the code that trained it, then warm-start a new run "
                         f"from that model directory with train.py --init-from")
    cfg = mm.MeshPadConfig.from_dict(ckpt["config"])
    model = mm.build_model(cfg)
    model.load_state_dict(ckpt["model"])
    return model


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="export a checkpoint to config.json + safetensors")
    ap.add_argument("checkpoint", help="RUN_DIR or a checkpoint.pt")
    ap.add_argument("out_dir")
    ap.add_argument("--dtype", default="bf16", choices=sorted(DTYPES))
    a = ap.parse_args(argv)
    out = export_model(load_checkpoint_model(a.checkpoint), a.out_dir, DTYPES[a.dtype])
    print(out)


if __name__ == "__main__":
    main()
