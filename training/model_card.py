"""Ship a trained run into ``models/<kind>/``: weights, config, loss curve and a model card.

    python3 training/model_card.py RUN_DIR models/addition --report eval-report/report.json \
        --data-note "40k samples of generator v1 (seed 1), then 40k of v2 (seed 3)"

The card's facts come from the run's ``summary.json``, ``val.csv`` and ``log.csv`` and, when
given, the evaluation's ``report.json``; nothing in it is typed by hand except ``--data-note``.

    python3 training/model_card.py --evaluation-only models/addition --report eval-report/report.json

rewrites only the evaluation section of a shipped card (after re-running the evaluation on the
same weights).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

ADDITION_KEYS = ["samples", "cd_1e3", "cd_1e3_single", "retrieval_cd_1e3", "cd_1e3_no_spec",
                 "valid_fraction", "sketch_cd_1e3", "addition_samples", "addition_cd_1e3",
                 "kept_faces_preserved_fraction", "tokens_per_s", "tokens_per_s_no_spec"]
DELETION_KEYS = ["deletion_samples", "deletion_vertex_precision", "deletion_vertex_recall",
                 "deletion_vertex_f1", "deletion_face_f1"]


def last_row(path: Path) -> dict:
    if not path.exists():
        return {}
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return rows[-1] if rows else {}


EVALUATION_HEADING = "## Evaluation (held-out test split)"


def rule_name(rule: dict) -> str:
    """A deletion rule of a study in words: `vertex` or `part` with its settings."""
    settings = ", ".join(f"{k.replace('_', ' ')} {v:g}" for k, v in rule.items() if k != "rule")
    return f"{rule['rule']} ({settings})"


def study_section(rep: dict, label: str) -> list[str]:
    """The rules of a `meshpad eval --deletion-only` study (deletion.json) as a table."""
    lines = [f"{label}:", "",
             "| rule | samples | vertex P / R / F1 | face P / R / F1 | damage edges | part accuracy |",
             "| --- | ---: | --- | --- | ---: | ---: |"]
    for r in rep["rules"][:2]:
        lines.append(
            f"| {rule_name(r['rule'])} | {r['samples']} | {r['vertex_precision']:.3f} / "
            f"{r['vertex_recall']:.3f} / {r['vertex_f1']:.3f} | {r['face_precision']:.3f} / "
            f"{r['face_recall']:.3f} / {r['face_f1']:.3f} | {r['damage_edges_mean']:.2f} | "
            f"{r['part_accuracy']:.3f} |")
    lines.append("")
    return lines


def evaluation_section(rep: dict, kind: str) -> list[str]:
    keys = ADDITION_KEYS if kind == "addition" else DELETION_KEYS
    lines = [EVALUATION_HEADING, "",
             f"`meshpad eval` report: {rep.get('command', '(see eval report)')}", "",
             "| metric | value |", "| --- | --- |"]
    for k in keys:
        if k in rep:
            v = rep[k]
            lines.append(f"| `{k}` | {v:.4g} |" if isinstance(v, float) else f"| `{k}` | {v} |")
    lines.append("")
    return lines


def update_evaluation(card_dir: Path, report: Path) -> None:
    kind = json.loads((card_dir / "config.json").read_text())["model_type"]
    card = (card_dir / "MODEL_CARD.md").read_text()
    head = card.split(EVALUATION_HEADING)[0].rstrip("\n")
    rep = json.loads(report.read_text())
    (card_dir / "MODEL_CARD.md").write_text(
        head + "\n\n" + "\n".join(evaluation_section(rep, kind)) + "\n")
    print(f"updated {card_dir / 'MODEL_CARD.md'}")


def schedule(args: dict) -> str:
    """The learning-rate schedule of a run's arguments, in words."""
    if args.get("total_tokens"):
        return (f"warm-up over {args['warmup_tokens']:,} supervised tokens then cosine to "
                f"{args['min_lr_ratio']}x at {args['total_tokens']:,}")
    return (f"warm-up {args['warmup_frac']} of the time budget then cosine to "
            f"{args['min_lr_ratio']}x")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--evaluation-only", type=Path, metavar="MODEL_DIR",
                    help="rewrite only the evaluation section of MODEL_DIR/MODEL_CARD.md")
    ap.add_argument("run", type=Path, nargs="?")
    ap.add_argument("out", type=Path, nargs="?")
    ap.add_argument("--report", type=Path)
    ap.add_argument("--study", type=Path, action="append", default=[], metavar="DELETION_JSON",
                    help="a `meshpad eval --deletion-only` deletion.json (repeatable), with "
                         "--study-label for each")
    ap.add_argument("--study-label", action="append", default=[],
                    help="what a --study measured, with its command")
    ap.add_argument("--data-note", default="")
    a = ap.parse_args(argv)
    if a.evaluation_only:
        if not a.report:
            ap.error("--evaluation-only needs --report")
        update_evaluation(a.evaluation_only, a.report)
        return
    if a.run is None or a.out is None:
        ap.error("RUN_DIR and OUT are required")

    summary = json.loads((a.run / "summary.json").read_text())
    kind = summary["model_type"]
    a.out.mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "model.safetensors"):
        shutil.copy2(a.run / "export" / name, a.out / name)
    if (a.run / "loss.png").exists():
        shutil.copy2(a.run / "loss.png", a.out / "loss.png")
    val = last_row(a.run / "val.csv")
    train = last_row(a.run / "log.csv")
    cfg = summary["config"]
    size_mb = (a.out / "model.safetensors").stat().st_size / 1e6
    inputs = ["2-channel sketch"]
    if cfg.get("view_features"):
        inputs.append(f"camera view ({cfg['view_features']} features of azimuth/elevation)")
    if cfg.get("vertex_features"):
        inputs.append(f"vertex features ({cfg['vertex_features']} per token)")
    if kind == "addition":
        inputs.append("kept mesh tokens")
    else:
        inputs.append("mesh tokens")
    init = summary.get("init_from")
    start = "from scratch"
    if init:
        old = init.get("config", {})
        new = [f"`{n}`" + (" (zero)" if n.startswith(("sketch.view.", "embed.vertex.")) else "")
               for n in init["new"]]
        start = (f"warm start from `{init['dir']}` (schema {old.get('schema_version', '?')}): "
                 f"{init['copied']} tensors copied, new: {', '.join(new) or 'none'}")

    lines = [
        f"# MeshPad {kind} model",
        "",
        f"Trained {'from scratch' if not init else 'from a warm start'} on this project's "
        f"procedural corpus (`meshpad dataset`, "
        f"`data/CARD.md`) by `training/train.py`; format in `engine/MODEL_SPEC.md`.",
        "",
        "## Facts",
        "",
        "| | |",
        "| --- | --- |",
        f"| parameters | {summary['parameters']:,} |",
        f"| schema | version {cfg.get('schema_version', '?')}, layout "
        f"`{cfg.get('sequence_layout', '?')}` |",
        f"| inputs | {', '.join(inputs)} |",
        f"| initialisation | {start} |",
        f"| size | d_model {cfg['d_model']}, {cfg['n_heads']} heads, FFN {cfg['d_ff']}, "
        f"{cfg['sketch_layers']} sketch layers, {cfg['layers']} layers, image {cfg['image_size']}, "
        f"patch {cfg['patch_size']} |",
        f"| weights | `model.safetensors`, {summary['args'].get('export_dtype', 'bf16')}, "
        f"{size_mb:.1f} MB |",
        f"| steps | {summary['steps']:,} |",
        f"| tokens seen | {summary['tokens_seen']:,} (the layouts' tokens, without the sketch "
        f"prefix and padding)"
        + (f"; {summary['target_tokens_seen']:,} supervised" if "target_tokens_seen" in summary
           else "") + " |",
        f"| wall time | {summary['wall_time_s'] / 60:.1f} min |",
        f"| hardware | {summary['hardware']}, {summary['device']}, {summary['threads']} torch threads "
        f"at the end, bf16 autocast {summary['bf16_autocast']}, torch {summary['torch']} |",
        f"| optimiser | AdamW lr {summary['args']['lr']}, {schedule(summary['args'])}, clip "
        f"{summary['args']['clip']}, {summary['args']['batch_tokens']} tokens per batch |",
        f"| data | {a.data_note or summary['train_samples']} |",
        "",
        "## Losses",
        "",
        f"Last training log row: `{json.dumps({k: v for k, v in train.items() if v})}`",
        "",
        f"Last validation: `{json.dumps({k: v for k, v in val.items() if v})}`",
        "",
        "![loss curves](loss.png)",
        "",
    ]
    if a.report and a.report.exists():
        lines += evaluation_section(json.loads(a.report.read_text()), summary["model_type"])
    if a.study:
        if len(a.study_label) != len(a.study):
            ap.error("give one --study-label per --study")
        lines += [EVALUATION_HEADING, ""]
        for path, label in zip(a.study, a.study_label):
            lines += study_section(json.loads(path.read_text()), label)
    (a.out / "MODEL_CARD.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
