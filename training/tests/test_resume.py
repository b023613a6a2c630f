"""The resume property: a run stopped (cleanly, by SIGTERM, or killed) and resumed follows the
same curve as the run made in one go; the token schedule; the data stream and its curriculum."""

import csv
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import torch

import train
from conftest import TRAINING
from data_stream import BatchStream, Curriculum
from shards import Shards

K = 30  # steps of the whole run (3 epochs of the small data set)

# a tiny fp32 run; the schedule (warm-up, cosine) and the curriculum's ramp span the K steps
TINY = ["--model", "addition", "--log-every", "1", "--batch-tokens", "2048", "--threads", "1",
        "--d-model", "32", "--n-heads", "4", "--d-ff", "64", "--layers", "1",
        "--sketch-layers", "1", "--no-bf16", "--total-tokens", "30000", "--warmup-tokens",
        "3000", "--lr", "3e-3", "--curriculum-frac", "0.4", "--curriculum-start", "0.2",
        "--ckpt-min", "1000"]


def tiny_args(data, run, *extra):
    return [*TINY, "--data", str(data), "--out", str(run), *extra]


def log_rows(run):
    with open(run / "log.csv", newline="") as f:
        return list(csv.DictReader(f))


CURVE = ("step", "lr", "loss", "head", "spec_y", "spec_z", "tokens", "target_tokens", "epoch",
         "edit_share")


def curve(run):
    return [tuple(r[k] for k in CURVE) for r in log_rows(run)]


def weights(run):
    return torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)["model"]


def assert_same_run(a, b):
    ca, cb = curve(a), curve(b)
    assert [int(r[0]) for r in cb] == list(range(1, K + 1))
    assert ca == cb
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=1e-6, atol=1e-7, msg=k)


@pytest.fixture(scope="module")
def straight(synth_dir, tmp_path_factory):
    """The reference: K steps in one period."""
    run = tmp_path_factory.mktemp("straight") / "run"
    train.main(tiny_args(synth_dir, run, "--max-steps", str(K)))
    rows = log_rows(run)
    assert len(rows) == K and int(rows[-1]["epoch"]) >= 2  # crossed epoch boundaries
    # the curriculum took fewer edit samples at first, all of them by the end
    assert float(rows[0]["edit_share"]) < 0.5 and float(rows[-1]["edit_share"]) == 1.0
    lrs = [float(r["lr"]) for r in rows]
    assert lrs[0] < lrs[2] and max(lrs) > lrs[-1]  # warm-up, then decay
    return run


def test_resumed_run_equals_the_straight_run(synth_dir, straight, tmp_path):
    run = tmp_path / "run"
    train.main(tiny_args(synth_dir, run, "--max-steps", "7"))
    assert len(log_rows(run)) == 7
    train.main(tiny_args(synth_dir, run, "--max-steps", "19", "--resume"))
    train.main(tiny_args(synth_dir, run, "--max-steps", str(K), "--resume"))
    assert_same_run(straight, run)
    for f in ("loss.png", "summary.json", "export/model.safetensors"):
        assert (run / f).exists(), f


def run_until_signalled(args, sig, after_step):
    """Runs train.py in a child process; once it has logged ``after_step``, sends ``sig``.
    Returns the child's exit status and its output."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen([sys.executable, str(TRAINING / "train.py"), *args],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    seen = []
    for line in p.stdout:
        seen.append(line)
        if f" step={after_step} " in line:
            p.send_signal(sig)
            break
    rest = p.stdout.read()
    return p.wait(), "".join(seen) + rest


def test_sigterm_checkpoints_and_the_resume_continues_the_curve(synth_dir, straight, tmp_path):
    run = tmp_path / "run"
    rc, out = run_until_signalled(tiny_args(synth_dir, run, "--max-steps", str(K)),
                                  signal.SIGTERM, 4)
    assert rc == 0, out
    assert "SIGTERM: checkpoint after this step" in out, out
    stopped = torch.load(run / "checkpoint.pt", weights_only=False)["progress"]["step"]
    assert 4 <= stopped < K, out  # stopped early, at a step boundary, with a checkpoint
    assert len(log_rows(run)) == stopped
    train.main(tiny_args(synth_dir, run, "--max-steps", str(K), "--resume"))
    assert_same_run(straight, run)


def test_a_killed_run_resumes_from_its_last_checkpoint(synth_dir, straight, tmp_path):
    run = tmp_path / "run"
    # a checkpoint after every step; SIGKILL lands anywhere, even in the middle of writing one
    args = tiny_args(synth_dir, run, "--max-steps", str(K), "--ckpt-min", "0")
    rc, out = run_until_signalled(args, signal.SIGKILL, 5)
    assert rc == -signal.SIGKILL, out
    saved = torch.load(run / "checkpoint.pt", weights_only=False)["progress"]["step"]
    assert saved >= 4
    train.main(tiny_args(synth_dir, run, "--max-steps", str(K), "--resume"))
    # the rows logged after that checkpoint were made again, once
    assert_same_run(straight, run)


def test_resume_refuses_what_would_change_the_run(synth_dir, tmp_path):
    run = tmp_path / "run"
    with pytest.raises(SystemExit, match="no checkpoint"):
        train.main(tiny_args(synth_dir, run, "--resume", "--max-steps", "1"))
    train.main(tiny_args(synth_dir, run, "--max-steps", "2"))
    with pytest.raises(SystemExit, match="--resume to continue"):
        train.main(tiny_args(synth_dir, run, "--max-steps", "3"))
    with pytest.raises(SystemExit, match="--init-from starts a new run"):
        train.main(tiny_args(synth_dir, run, "--max-steps", "3", "--resume", "--init-from",
                             str(run / "export")))
    with pytest.raises(SystemExit, match=r"--lr 0.001 \(the run has 0.003\)"):
        train.main([*tiny_args(synth_dir, run, "--max-steps", "3", "--resume"), "--lr", "1e-3"])
    with pytest.raises(SystemExit, match="--total-tokens"):
        train.main([*tiny_args(synth_dir, run, "--max-steps", "3", "--resume"),
                    "--total-tokens", "9"])
    # the same values, or none, are fine; a new run needs a length
    train.main(tiny_args(synth_dir, run, "--max-steps", "3", "--resume"))
    assert len(log_rows(run)) == 3
    args = [a for a in tiny_args(synth_dir, tmp_path / "new", "--max-steps", "1")]
    i = args.index("--total-tokens")
    del args[i : i + 2]
    with pytest.raises(SystemExit, match="--total-tokens N is required"):
        train.main(args)


def test_a_complete_run_stops_at_its_token_budget(synth_dir, tmp_path):
    run = tmp_path / "run"
    args = [*tiny_args(synth_dir, run), "--total-tokens", "1500", "--warmup-tokens", "100"]
    train.main(args)
    rows = log_rows(run)
    assert int(rows[-1]["target_tokens"]) >= 1500 > int(rows[-2]["target_tokens"])
    assert float(rows[-1]["lr"]) > 3e-3 * 0.05  # the last step's lr is set before it ran
    ck = torch.load(run / "checkpoint.pt", weights_only=False)
    assert ck["complete"] and ck["run"]["total_tokens"] == 1500
    train.main([*args, "--resume"])  # nothing left to do
    assert len(log_rows(run)) == len(rows)


def test_token_schedule_warms_up_then_reaches_the_floor_at_the_total():
    run = {"total_tokens": 1000, "warmup_tokens": 100, "lr": 1e-3, "min_lr_ratio": 0.1}
    lr = [train.lr_at_tokens(t, run) for t in range(0, 1001, 10)]
    assert lr[0] < lr[5] < lr[10] and lr[10] == pytest.approx(1e-3)
    assert all(a >= b for a, b in zip(lr[10:], lr[11:]))
    assert lr[-1] == pytest.approx(1e-4) and train.lr_at_tokens(5000, run) == pytest.approx(1e-4)


def stream_for(sh, seed=4, curriculum=None, pool=40):
    lengths = sh.lengths("addition")
    sup = np.diff(sh.target[1]) + 1
    return BatchStream(lengths, sup, lengths <= 400, sh.scratch.astype(bool), 1024, 64, seed,
                       curriculum, pool=pool)


def test_stream_state_round_trip_gives_the_same_batches(synth_dir):
    sh = Shards.load(synth_dir)
    cur = Curriculum(0.1, 3000)
    ref = stream_for(sh, curriculum=cur)
    tokens, want = 0, []
    for _ in range(120):
        b = ref.next_batch(tokens)
        want.append(b)
        tokens += 50 * len(b)
    assert ref.epoch >= 3
    for cut in (1, 13, 37, 80):
        s = stream_for(sh, curriculum=cur)
        tokens, got = 0, []
        for i in range(120):
            if i == cut:
                st = s.state_dict()
                s = stream_for(sh, curriculum=cur)
                s.load_state_dict(st)
            b = s.next_batch(tokens)
            got.append(b)
            tokens += 50 * len(b)
        assert got == want, cut
    # every eligible sample once per epoch without a curriculum; never an ineligible one
    s = stream_for(sh)
    eligible = set(np.flatnonzero(sh.lengths("addition") <= 400).tolist())
    seen = []
    while s.epoch == 0 or s.pending:
        seen += s.next_batch(0)
        if s.index >= sh.count and not s.pending:
            break
    assert sorted(seen) == sorted(eligible)
    with pytest.raises(ValueError, match="seed"):
        stream_for(sh, seed=5).load_state_dict(st)


def test_curriculum_takes_from_scratch_samples_first(synth_dir):
    sh = Shards.load(synth_dir)
    scratch = sh.scratch.astype(bool)
    early = stream_for(sh, curriculum=Curriculum(0.0, 10**9))
    for _ in range(10):
        assert all(scratch[i] for i in early.next_batch(0))
    late = stream_for(sh, curriculum=Curriculum(0.0, 10))
    ids = [i for _ in range(30) for i in late.next_batch(10**6)]
    assert not all(scratch[i] for i in ids)
    with pytest.raises(ValueError, match="takes no sample"):
        BatchStream(sh.lengths("addition"), np.ones(sh.count), np.ones(sh.count, bool),
                    np.zeros(sh.count, bool), 1024, 64, 1, Curriculum(0.0, 10**9)).next_batch(0)


def test_a_resumed_deletion_run_equals_the_straight_run(synth_v2_dir, tmp_path):
    args = ["--model", "deletion", "--data", str(synth_v2_dir), "--log-every", "1",
            "--batch-tokens", "2048", "--threads", "1", "--d-model", "32", "--n-heads", "4",
            "--d-ff", "64", "--layers", "1", "--sketch-layers", "1", "--no-bf16",
            "--total-tokens", "5000", "--warmup-tokens", "500", "--curriculum"]
    train.main([*args, "--out", str(tmp_path / "a"), "--max-steps", "10"])
    train.main([*args, "--out", str(tmp_path / "b"), "--max-steps", "4"])
    train.main([*args, "--out", str(tmp_path / "b"), "--max-steps", "10", "--resume"])
    keys = ("step", "lr", "loss", "del_bce", "tokens", "target_tokens", "edit_share")
    a, b = ([tuple(r[k] for k in keys) for r in log_rows(tmp_path / r)] for r in "ab")
    assert len(a) == 10 and a == b
    wa, wb = weights(tmp_path / "a"), weights(tmp_path / "b")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
