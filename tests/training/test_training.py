"""Training: config validation, a tiny end-to-end run, exact resume, NaN skipping,
checkpoint safety and two-process DDP on gloo. Tiny networks, 2-4 steps each."""

from __future__ import annotations

import csv
import json
import math
import os
import pickle
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.config import (  # noqa: E402
    apply_overrides,
    load_config,
    load_preset,
    parse_set,
    resolve_config,
)
from satpose.data.example import write_example_dataset  # noqa: E402
from satpose.errors import SatposeError  # noqa: E402
from satpose.model import weights as W  # noqa: E402
from satpose.training import checkpoint as ckpt  # noqa: E402


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ds")
    return write_example_dataset(root, layout="speedplus", n_train=4, n_test=2, size=(128, 80))


# --------------------------------------------------------------------------- config


def test_presets_validate_and_differ():
    quick, paper = load_preset("quick"), load_preset("paper")
    assert paper.data.max_train_images == 12000
    assert paper.runtime.amp and paper.runtime.device == "cuda"
    assert paper.model.pose.input_size[0] > quick.model.pose.input_size[0]
    assert quick.data.augment.blur_sigma == 1.0 and quick.data.augment.noise_var == 0.0022


def test_unknown_key_is_named(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("optim:\n  lrr: 0.1\n")
    with pytest.raises(SatposeError, match=r"optim\.lrr: unknown key"):
        resolve_config("quick", f)


def test_bad_value_is_named(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("data:\n  batch_size: 0\n")
    with pytest.raises(SatposeError, match=r"c\.yaml.*data\.batch_size"):
        resolve_config("quick", f)
    f.write_text("- a list\n")
    with pytest.raises(SatposeError, match="mapping"):
        resolve_config("quick", f)
    f.write_text("data: [unclosed\n")
    with pytest.raises(SatposeError, match="not valid YAML"):
        resolve_config("quick", f)
    with pytest.raises(SatposeError, match="unknown preset"):
        resolve_config("fast")


def test_file_deep_merges_over_preset(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("model:\n  pose:\n    dropout: 0.3\n")
    cfg = resolve_config("quick", f)
    quick = load_preset("quick")
    assert cfg.model.pose.dropout == 0.3
    assert cfg.model.pose.d_model == quick.model.pose.d_model  # sibling kept
    assert cfg.optim == quick.optim


def test_apply_overrides_and_parse_set():
    cfg = apply_overrides(
        load_preset("quick"), {"optim.lr": 1e-3, "model.pose.dropout": 0.1, "seed": 5}
    )
    assert (cfg.optim.lr, cfg.model.pose.dropout, cfg.seed) == (1e-3, 0.1, 5)
    with pytest.raises(SatposeError, match="unknown key"):
        apply_overrides(cfg, {"optim.nope": 1})
    with pytest.raises(SatposeError, match="not a config section"):
        apply_overrides(cfg, {"seed.x": 1})
    with pytest.raises(SatposeError, match="nhead"):  # the model's own validator
        apply_overrides(cfg, {"model.pose.nhead": 3})
    assert parse_set(["optim.lr=1e-3", "data.augment.enabled=false"]) == {
        "optim.lr": 1e-3,
        "data.augment.enabled": False,
    }
    with pytest.raises(SatposeError, match="KEY=VALUE"):
        parse_set(["optim.lr"])


# --------------------------------------------------------------------------- checkpoints


def test_weights_round_trip_and_errors(tmp_path):
    net = torch.nn.Linear(3, 2)
    p = tmp_path / "pose.safetensors"
    W.save_weights(p, net.state_dict(), kind="pose", config={"a": 1})
    state, conf = W.load_weights(p, kind="pose")
    assert conf == {"a": 1} and torch.equal(state["weight"], net.weight)
    with pytest.raises(SatposeError, match="expected 'detector'"):
        W.load_weights(p, kind="detector")
    p.write_bytes(p.read_bytes()[:40])
    with pytest.raises(SatposeError, match="safetensors"):
        W.load_weights(p, kind="pose")
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(SatposeError, match="not a satpose weights file"):
        W.load_weights(tmp_path / "foreign.safetensors", kind="pose")
    with pytest.raises(SatposeError, match="do not fit"):
        W.load_state_dict_checked(torch.nn.Linear(4, 2), state, p)


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_state_is_loaded_without_code(tmp_path):
    good = tmp_path / "last.ckpt"
    ckpt.save_state(good, {"w": torch.ones(2), "rng": ckpt.rng_state()})
    st = ckpt.load_state(good)
    assert torch.equal(st["w"], torch.ones(2))
    ckpt.set_rng_state(st["rng"])  # the saved RNG states read back and apply
    bad = tmp_path / "evil.ckpt"
    with bad.open("wb") as f:
        pickle.dump({"format": ckpt.STATE_FORMAT, "x": _Evil()}, f)
    with pytest.raises(SatposeError, match="not a readable satpose checkpoint"):
        ckpt.load_state(bad)
    trunc = tmp_path / "trunc.ckpt"
    trunc.write_bytes(good.read_bytes()[:100])
    with pytest.raises(SatposeError, match="trunc.ckpt"):
        ckpt.load_state(trunc)
    other = tmp_path / "other.ckpt"
    torch.save({"model": torch.ones(1)}, other)
    with pytest.raises(SatposeError, match="not a satpose training checkpoint"):
        ckpt.load_state(other)


# --------------------------------------------------------------------------- training


def _final_weights(run: Path) -> dict:
    st = ckpt.load_state(run / "checkpoints" / "last.ckpt")
    return {**{f"p.{k}": v for k, v in st["pose"].items()}, **st["detector"]}


def test_end_to_end_run_folder(tiny_data, tmp_path, tiny_config):
    from satpose.training.api import train

    run = tmp_path / "run"
    res = train(tiny_data, run, tiny_config(), progress=False)
    for name in (
        "config.yaml",
        "dataset.json",
        "checkpoints/last.ckpt",
        "pose.safetensors",
        "detector.safetensors",
        "history.csv",
        "train_histogram.json",
    ):
        assert (run / name).is_file(), name
    assert any((run / "tb").iterdir())
    assert res.finished and res.steps == 4 and len(res.history) == 2
    assert np.isfinite(res.best_score) and res.best_epoch in (0, 1)
    rows = list(csv.DictReader((run / "history.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [0, 1]
    assert float(rows[res.best_epoch]["val_speed_score"]) == pytest.approx(res.best_score)
    assert load_config(run / "config.yaml") == tiny_config()
    rec = json.loads((run / "dataset.json").read_text())
    assert rec["layout"] == "speedplus" and rec["camera"]["width"] == 128
    # a finished run is not trained over unless asked
    with pytest.raises(SatposeError, match="finished"):
        train(tiny_data, run, tiny_config(), progress=False)
    with pytest.raises(SatposeError, match="different config"):
        train(tiny_data, run, tiny_config(seed=3), progress=False)
    (run / "eval").mkdir()
    again = train(tiny_data, run, tiny_config(seed=3), overwrite=True, progress=False)
    assert again.finished and len(again.history) == 2 and not (run / "eval").exists()
    assert load_config(run / "config.yaml").seed == 3
    other = tmp_path / "not_a_run"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(SatposeError, match="not a satpose run"):
        train(tiny_data, other, tiny_config(), overwrite=True, progress=False)


def _process_state() -> tuple:
    """The process-wide state a library call must leave alone."""
    import random

    np_state = np.random.get_state()
    return (
        torch.get_num_threads(),
        torch.get_rng_state(),
        random.getstate(),
        np_state[0],
        np_state[1].copy(),
        np_state[2:],
    )


def _same_process_state(a: tuple, b: tuple) -> bool:
    return (
        a[0] == b[0]
        and torch.equal(a[1], b[1])
        and a[2] == b[2]
        and a[3] == b[3]
        and np.array_equal(a[4], b[4])
        and a[5] == b[5]
    )


def test_exact_resume(tiny_data, tmp_path, tiny_config):
    """Killed and resumed ends bit for bit where an uninterrupted run ends, whatever
    the caller's generators hold, and leaves the caller's process state as it was."""
    import random

    from satpose.training.api import train_run

    cfg = tiny_config(**{"optim.epochs": 2, "model.pose.dropout": 0.2, "runtime.threads": 2})
    torch.manual_seed(123)
    before = _process_state()
    straight = train_run(tiny_data, tmp_path / "a", cfg, progress=False)
    assert _same_process_state(before, _process_state()), "train_run changed the process"
    torch.manual_seed(7)
    np.random.seed(7)
    random.seed(7)
    part = train_run(
        tiny_data, tmp_path / "b", apply_overrides(cfg, {"runtime.max_steps": 1}), progress=False
    )
    assert not part.finished and part.stopped_by == "max_steps" and part.steps == 1
    torch.rand(5)  # the caller's generator moves on between the two calls
    before = _process_state()
    rest = train_run(tiny_data, tmp_path / "b", cfg, progress=False)
    assert _same_process_state(before, _process_state()), "resuming changed the process"
    assert rest.finished and rest.steps == straight.steps == 4
    a, b = _final_weights(tmp_path / "a"), _final_weights(tmp_path / "b")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a), "resumed weights differ"
    assert rest.best_score == straight.best_score


def test_configure_process_sets_threads_and_seeds(tiny_config):
    import random

    from satpose.training.runtime import configure_process, seeded_rng

    threads = torch.get_num_threads()
    try:
        configure_process(tiny_config(seed=5, **{"runtime.threads": 2}))
        assert torch.get_num_threads() == 2
        drawn = (torch.rand(3), np.random.rand(3), random.random())
        configure_process(tiny_config(seed=5))
        with seeded_rng(6):  # draws inside do not move the caller's generators
            inside = (torch.rand(3), np.random.rand(3), random.random())
        after = (torch.rand(3), np.random.rand(3), random.random())
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(drawn[0], after[0]) and np.array_equal(drawn[1], after[1])
    assert drawn[2] == after[2]
    assert not torch.equal(inside[0], drawn[0]) and inside[2] != drawn[2]


def test_nonfinite_batch_is_skipped(tiny_data, tmp_path, tiny_config):
    from satpose.training.api import TrainingDiverged, train_run

    cfg = tiny_config(**{"optim.epochs": 1})

    def nan_at_1(step, loss):
        return loss * float("nan") if step == 1 else loss

    res = train_run(tiny_data, tmp_path / "r", cfg, progress=False, loss_hook=nan_at_1)
    assert res.nonfinite_skipped == 1 and res.steps == 2
    st = ckpt.load_state(tmp_path / "r" / "checkpoints" / "last.ckpt")
    assert st["nonfinite_skipped"] == 1
    for v in [*st["pose"].values(), *st["detector"].values()]:
        if v.is_floating_point():
            assert torch.isfinite(v).all()
    # the NaN batch (the last) changed nothing: same weights as stopping before it
    train_run(
        tiny_data, tmp_path / "s", apply_overrides(cfg, {"runtime.max_steps": 1}), progress=False
    )
    a, b = _final_weights(tmp_path / "r"), _final_weights(tmp_path / "s")
    assert all(torch.equal(a[k], b[k]) for k in a)
    always_nan = tiny_config(**{"optim.epochs": 1, "optim.max_nonfinite": 0})
    with pytest.raises(TrainingDiverged, match="non-finite"):
        train_run(
            tiny_data,
            tmp_path / "d",
            always_nan,
            progress=False,
            loss_hook=lambda s, loss: loss * float("inf"),
        )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_two_processes_gloo(tiny_data, tmp_path, tiny_config):
    """torchrun-style environment, 2 CPU processes: both ranks end with the same
    weights and only rank 0 writes the run folder."""
    cfg = tiny_config(**{"optim.epochs": 1, "data.batch_size": 1})
    cfg_file = tmp_path / "cfg.yaml"
    cfg_file.write_text(cfg.to_yaml())
    script = tmp_path / "worker.py"
    script.write_text(
        textwrap.dedent(
            """
            import sys, torch
            from pathlib import Path
            torch.set_num_threads(1)
            import torch.distributed as dist
            from satpose.config import load_config
            from satpose.training.api import train_run
            data, out, cfg_file, dump = map(Path, sys.argv[1:5])
            res = train_run(data, out, load_config(cfg_file), progress=False)
            rank = dist.get_rank()
            st = {
                f"{name}.{k}": v.detach().clone()
                for name, m in res.models.items()
                for k, v in m.state_dict().items()
            }
            torch.save(st, dump.with_suffix(f".{rank}.pt"))
            print("steps", res.steps)
            """
        )
    )
    port = _free_port()
    procs = []
    for rank in range(2):
        env = {
            **os.environ,
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
            "RANK": str(rank),
            "LOCAL_RANK": str(rank),
            "WORLD_SIZE": "2",
            "OMP_NUM_THREADS": "1",
        }
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    str(script),
                    str(tiny_data),
                    str(tmp_path / "run"),
                    str(cfg_file),
                    str(tmp_path / "w"),
                ],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        )
    outs = [p.communicate(timeout=240)[0] for p in procs]
    for p, o in zip(procs, outs, strict=True):
        assert p.returncode == 0, o[-3000:]
    w0 = torch.load(tmp_path / "w.0.pt", weights_only=True)
    w1 = torch.load(tmp_path / "w.1.pt", weights_only=True)
    assert w0.keys() == w1.keys() and len(w0) > 10
    assert all(torch.equal(w0[k], w1[k]) for k in w0)
    # 4 images, batch 1 per rank, 2 ranks: 2 steps each
    assert "steps 2" in outs[0] and "steps 2" in outs[1]
    assert (tmp_path / "run" / "pose.safetensors").is_file()


def test_schedule_fit_to_minutes(monkeypatch):
    from satpose.training import schedule
    from satpose.training.distributed import DistInfo

    f = schedule.WarmupCosine(1000, 0.05, 0.01, "cosine")
    assert f(0) == pytest.approx(1 / 50) and f(49) == pytest.approx(1.0)
    assert f(1000) == pytest.approx(0.01)
    f.refit(200)
    assert f.warmup == 50 and f(200) == pytest.approx(0.01) and f(125) == pytest.approx(0.505)
    # 1 s per step, 60 s budget less 5 %, 15 s spent, validations of 2 s every 20 steps
    fit = schedule.BudgetFitter(1.0, 100.0, 1000, n_batches=20)
    for step in range(1, 16):
        fit.add_step(1.0, step)
    fit.add_validation(2.0)
    assert fit.due() and fit.timed == 12
    monkeypatch.setattr(schedule.time, "monotonic", lambda: 115.0)
    left = 57.0 - 15.0  # 42 steps' worth, 3 validations (ends near step 57)
    assert fit.end_step(15, DistInfo()) == 15 + int(left - 3 * 2.0)
    fit.add_step(1.0, 16)
    assert not fit.due()


def test_paper_preset_runs_on_cpu(tiny_data, tmp_path, tiny_overrides):
    """The GPU preset's code path (AMP requested, the paper's optimiser settings) on
    CPU, with the networks shrunk: AMP is skipped off CUDA and training is float32."""
    from satpose.training.api import train_run

    cfg = apply_overrides(
        load_preset("paper"),
        {**tiny_overrides, "data.max_train_images": 4, "data.workers": 0, "optim.epochs": 1},
    )
    assert cfg.runtime.amp
    res = train_run(tiny_data, tmp_path / "p", cfg, progress=False)
    assert res.finished and res.steps == 2 and np.isfinite(res.best_score)
    st = ckpt.load_state(tmp_path / "p" / "checkpoints" / "last.ckpt")
    assert all(v.dtype != torch.float16 for v in st["pose"].values())
    with pytest.raises(SatposeError, match="CUDA is not available"):
        if torch.cuda.is_available():
            pytest.skip("has CUDA")
        train_run(tiny_data, tmp_path / "q", apply_overrides(cfg, {"runtime.device": "cuda"}))


def test_pose_every_trains_the_pose_network_on_every_kth_step_only(
    tiny_data, tmp_path, tiny_config
):
    from torch.utils.data import DataLoader

    from satpose.training.trainer import Trainer

    cfg = tiny_config(**{"optim.pose_every": 3})
    tr = Trainer(tiny_data, tmp_path / "run", cfg, progress=False)
    tr.setup()
    batch = next(iter(DataLoader(tr.train_ds, batch_size=2)))
    nets = tr.nets

    def snapshot(module):
        return [p.detach().clone() for p in module.parameters()]

    def same(before, module):
        return [torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True)]

    for step in range(4):
        pose0, det0 = snapshot(nets.pose), snapshot(nets.detector)
        _, lp, ld = nets.train_step(batch, tr.cfg, tr.device, tr.info, step=step)
        pose_moved, det_moved = not all(same(pose0, nets.pose)), not all(same(det0, nets.detector))
        assert det_moved and ld > 0, step
        assert pose_moved == (step % 3 == 0), step
        # the pose loss of a step without the pose network is NaN (not a 0 to average)
        assert (lp > 0) == (step % 3 == 0) and math.isnan(lp) == (step % 3 != 0), step
    # 0: the detector alone
    cfg0 = tiny_config(**{"optim.pose_every": 0})
    pose0 = snapshot(nets.pose)
    for step in range(3):
        _, lp, _ = nets.train_step(batch, cfg0, tr.device, tr.info, step=step)
        assert math.isnan(lp)
    assert all(same(pose0, nets.pose))


def test_loss_meter_averages_the_pose_loss_over_pose_steps_only():
    from satpose.training.progress import LossMeter

    m = LossMeter()
    for losses in ((3.0, 2.0, 1.0), (1.0, math.nan, 1.0), (1.0, math.nan, 0.5), (5.0, 4.0, 0.5)):
        m.add(losses)
    assert (m.n, m.n_pose) == (4, 2)
    assert m.means() == [2.5, 3.0, 0.75]
    empty = LossMeter()
    empty.add((1.0, math.nan, 1.0))
    assert math.isnan(empty.means()[1]) and empty.means()[0] == 1.0


@pytest.mark.parametrize("channels_last", [True, False])
def test_channels_last_layout_gives_the_same_networks(tmp_path, tiny_config, channels_last):
    from satpose.training.networks import Networks

    torch.manual_seed(0)
    nets = Networks.build(tiny_config(**{"runtime.channels_last": True}), torch.device("cpu"), 10)
    torch.manual_seed(0)
    ref = Networks.build(tiny_config(**{"runtime.channels_last": False}), torch.device("cpu"), 10)
    convs = [p for p in nets.detector.parameters() if p.dim() == 4 and p.shape[1] > 1]
    assert convs and all(p.is_contiguous(memory_format=torch.channels_last) for p in convs)
    assert not any(p.is_contiguous() for p in convs if p.shape[-1] > 1)
    assert all(p.is_contiguous() for p in ref.detector.parameters())
    for a, b in ((nets.detector, ref.detector), (nets.pose, ref.pose)):
        a.eval()
        b.eval()
        size = a.cfg.input_size if hasattr(a, "cfg") else (64, 64)
        x = torch.rand(2, 1, *size, generator=torch.Generator().manual_seed(1))
        with torch.no_grad():
            ya, yb = a(x), b(x)
        for u, v in zip(
            ya.values() if isinstance(ya, dict) else [ya],
            yb.values() if isinstance(yb, dict) else [yb],
            strict=True,
        ):
            torch.testing.assert_close(u, v, rtol=1e-4, atol=1e-5)
    # what is saved does not depend on the layout: plain contiguous tensors, equal values
    cfg = tiny_config(**{"runtime.channels_last": channels_last})
    chosen = nets if channels_last else ref
    chosen.save_weights(tmp_path, cfg)
    state, _ = W.load_weights(tmp_path / "detector.safetensors", kind="detector")
    for k, v in ref.detector.state_dict().items():
        assert state[k].is_contiguous() and torch.equal(state[k], v), k


def test_fine_tune_from_weights_with_other_pose_heads(tmp_path, tiny_config):
    from satpose.training.networks import Networks

    both = tiny_config(**{"model.pose.heads": ["transformer", "keypoints"]})
    kp_only = tiny_config(**{"model.pose.heads": ["keypoints"]})
    torch.manual_seed(1)
    src = Networks.build(kp_only, torch.device("cpu"), 10)
    src.save_weights(tmp_path / "src", kp_only)
    torch.manual_seed(2)
    nets = Networks.build(both, torch.device("cpu"), 10)
    before = {k: v.clone() for k, v in nets.pose.state_dict().items()}
    notes = nets.load_initial(str(tmp_path / "src"))
    assert len(notes) == 1 and "no transformer head" in notes[0]
    got, want = nets.pose.state_dict(), src.pose.state_dict()
    for k, v in got.items():
        if k.startswith(("translation.", "orientation.")):
            assert torch.equal(v, before[k]), k  # kept its initial weights
        else:
            assert torch.equal(v, want[k]), k  # backbone and keypoint head loaded
    for k, v in nets.detector.state_dict().items():
        assert torch.equal(v, src.detector.state_dict()[k]), k
    # the other way: the transformer head of the weights is dropped
    nets.save_weights(tmp_path / "both", both)
    back = Networks.build(kp_only, torch.device("cpu"), 10)
    notes = back.load_initial(str(tmp_path / "both"))
    assert len(notes) == 1 and "not in this config" in notes[0]
    for k, v in back.pose.state_dict().items():
        assert torch.equal(v, got[k]), k
    # a different backbone is still an error
    other = tiny_config(**{"model.pose.heads": ["keypoints"], "model.pose.backbone": "lcnet_050"})
    with pytest.raises(SatposeError, match="do not fit"):
        Networks.build(other, torch.device("cpu"), 10).load_initial(str(tmp_path / "src"))


def test_reinit_starts_a_head_from_random_weights(tmp_path, tiny_config):
    """optim.reinit: the named head is not loaded (another depth may then be trained),
    the rest is; without it the same weights load whole."""
    from satpose.training.networks import Networks

    both = tiny_config(**{"model.pose.heads": ["transformer", "keypoints"]})
    torch.manual_seed(1)
    src = Networks.build(both, torch.device("cpu"), 10)
    src.save_weights(tmp_path / "src", both)
    deeper = tiny_config(
        **{"model.pose.heads": ["transformer"], "model.pose.num_encoder_layers": 3}
    )
    with pytest.raises(SatposeError, match="do not fit"):
        Networks.build(deeper, torch.device("cpu"), 10).load_initial(str(tmp_path / "src"))
    torch.manual_seed(2)
    nets = Networks.build(deeper, torch.device("cpu"), 10)
    before = {k: v.clone() for k, v in nets.pose.state_dict().items()}
    notes = nets.load_initial(str(tmp_path / "src"), reinit=("transformer",))
    assert any("transformer head from random weights (optim.reinit)" in n for n in notes)
    assert any("keypoints head is not in this config" in n for n in notes)
    assert nets.random_heads == ("transformer",)
    want = src.pose.state_dict()
    for k, v in nets.pose.state_dict().items():
        if k.startswith(("translation.", "orientation.")):
            assert torch.equal(v, before[k]), k
        else:
            assert torch.equal(v, want[k]), k  # the backbone


def test_backbone_and_detector_learning_rates_reach_their_parameters(tiny_config):
    from satpose.training.networks import Networks

    cfg = tiny_config(**{"optim.lr": 1e-3, "optim.backbone_lr": 1e-4, "optim.detector_lr": 2e-4})
    nets = Networks.build(cfg, torch.device("cpu"), 10)
    lr_of = {id(p): g["lr"] for g in nets.optimizer.param_groups for p in g["params"]}
    heads = {m for mods in nets.pose.HEAD_MODULES.values() for m in mods}
    for name, child in nets.pose.named_children():
        want = 1e-3 if name in heads else 1e-4
        assert {lr_of[id(p)] for p in child.parameters()} == {want}, name
    assert {lr_of[id(p)] for p in nets.detector.parameters()} == {2e-4}
    n = sum(1 for _ in nets.pose.parameters()) + sum(1 for _ in nets.detector.parameters())
    assert len(lr_of) == n  # every parameter in one group
    # the schedule scales each group from its own rate
    nets.optimizer.step()
    nets.scheduler.step()
    rates = np.array([g["lr"] / g["initial_lr"] for g in nets.optimizer.param_groups])
    assert 0 < rates[0] < 1
    np.testing.assert_allclose(rates, rates[0], rtol=1e-12)
