"""training/pool/paired.py on two deletion studies: per-sample pairs of one rule's list."""

import json
import subprocess
import sys
from pathlib import Path

PAIRED = Path(__file__).resolve().parents[1] / "pool" / "paired.py"


def study(vertex_f1):
    rules = [{"rule": {"kind": "vertex"}}, {"rule": {"kind": "part", "threshold": 0.3}}]
    return {
        "rules": rules,
        "per_sample": [
            {"index": i, "category": "chair", "vertex_f1": v, "face_f1": v,
             "opened_edges": [0, 0], "damage_edges": [0, 0]}
            for i, v in enumerate(vertex_f1)
        ],
    }


def run(tmp_path, a, b, *extra):
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    return subprocess.run([sys.executable, str(PAIRED), "--deletion", str(pa), str(pb), *extra],
                          capture_output=True, text=True)


def test_deletion_studies_pair_one_rule(tmp_path):
    a = study([[0.5, 0.9], [0.6, 1.0], [0.7, 0.8]])
    b = study([[0.5, 0.8], [0.6, 0.8], [0.7, 0.8]])
    out = run(tmp_path, a, b, "--rule", "1", "--field", "vertex_f1")
    assert out.returncode == 0, out.stderr
    assert '"kind": "part"' in out.stdout
    assert "3 paired samples" in out.stdout and "mean diff" in out.stdout and "+0.100" in out.stdout


def test_deletion_studies_of_other_samples_are_refused(tmp_path):
    a = study([[0.5, 0.9], [0.6, 1.0]])
    b = study([[0.5, 0.8], [0.6, 0.8], [0.7, 0.8]])
    out = run(tmp_path, a, b, "--field", "vertex_f1")
    assert out.returncode != 0 and "same samples" in out.stderr
