"""Shared fixtures: import path and small synthetic data sets (SHARDS.md v1 and v2, numpy-built)."""

import sys
from pathlib import Path

import pytest
import torch

TRAINING = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(TRAINING))

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory):
    from synth_data import write_synthetic_shards

    return write_synthetic_shards(tmp_path_factory.mktemp("synth"), 96, seed=3, per_shard=40,
                                  max_runs=4)


@pytest.fixture(scope="session")
def synth_v2_dir(tmp_path_factory):
    """Format v2: the same samples as ``synth_dir`` plus ``del_features``."""
    from synth_data import write_synthetic_shards

    return write_synthetic_shards(tmp_path_factory.mktemp("synth_v2"), 96, seed=3, per_shard=40,
                                  max_runs=4, del_features=True)


# (azimuth, elevation) in degrees: the top-front-left evaluation view
VIEW = (-45.0, 30.0)


SMALL = dict(d_model=32, n_heads=4, d_ff=64, sketch_layers=1, layers=2, image_size=128,
             patch_size=16, max_seq_len=512)
