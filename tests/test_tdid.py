"""TDID: shapes, a learning step, checkpoints and their errors, the missing-torch message."""
from __future__ import annotations

import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # tiny tensors: threads only add overhead (and stall on a busy machine)

from avskit.errors import AvskitError, CheckpointError, MissingExtraError  # noqa: E402
from avskit.registry import get_registry  # noqa: E402
from avskit_detectors.tdid import DEFAULT_CHECKPOINT, TDIDDetector  # noqa: E402
from avskit_detectors.tdid.core import load_checkpoint, save_checkpoint  # noqa: E402
from avskit_detectors.tdid.model import TDID, make_config, rpn_loss, rpn_targets  # noqa: E402
from avskit_detectors.testing import tiny_scene  # noqa: E402

TINY = {"backbone": "small", "channels": 16, "image_width": 64, "target_size": 16}


def _inputs(b=2, h=48, w=64, s=16):
    g = torch.Generator().manual_seed(0)
    return torch.randn(b, 3, h, w, generator=g), torch.randn(b, 2, 3, s, s, generator=g)


def test_forward_shapes():
    torch.manual_seed(0)
    m = TDID(TINY)
    img, views = _inputs()
    cls, box = m(img, views)
    hf, wf = m._feat_shape
    assert (hf, wf) == (48 // 8, 64 // 8)
    assert cls.shape == (2, hf * wf * 9, 2) and box.shape == (2, hf * wf * 9, 4)
    assert m.anchors(hf, wf).shape == (hf * wf * 9, 4)
    assert m.embed_targets(views).shape == (2, 2, 16)


def test_full_backbone_is_vgg16_bn_stride_16():
    m = TDID("full")
    convs = [x for x in m.features if isinstance(x, torch.nn.Conv2d)]
    assert len(convs) == 13 and convs[-1].out_channels == 512
    assert sum(isinstance(x, torch.nn.MaxPool2d) for x in m.features) == 4  # no last pool: stride 16


def test_training_step_decreases_loss():
    torch.manual_seed(0)
    m = TDID(TINY)
    img, views = _inputs()
    gts = [torch.tensor([[16.0, 8.0, 40.0, 32.0]]), torch.zeros((0, 4))]
    anchors = None
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    losses = []
    for _ in range(15):
        cls, box = m(img, views)
        if anchors is None:
            anchors = m.anchors(*m._feat_shape)
            targets = [rpn_targets(anchors, g, generator=torch.Generator().manual_seed(1)) for g in gts]
        loss = torch.stack([rpn_loss(cls[i], box[i], *targets[i]) for i in range(2)]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0]


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    m = TDID(TINY).eval()
    p = save_checkpoint(m, tmp_path / "ck.pt", {"note": "test"})
    m2, meta = load_checkpoint(p)
    assert meta["note"] == "test" and m2.config == m.config
    img, views = _inputs()
    with torch.no_grad():
        a, b = m(img, views), m2(img, views)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    raw = torch.load(p, weights_only=True)
    assert set(raw) >= {"config", "state_dict"}


def test_wrong_shape_checkpoint(tmp_path):
    m = TDID(TINY)
    p = save_checkpoint(m, tmp_path / "ck.pt")
    raw = torch.load(p, weights_only=True)
    raw["config"] = dict(raw["config"], channels=32)  # state dict no longer fits the config
    torch.save(raw, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="shape"):
        load_checkpoint(tmp_path / "bad.pt")
    raw["state_dict"].pop("cls_head.weight")
    raw["config"]["channels"] = 16
    torch.save(raw, tmp_path / "missing.pt")
    with pytest.raises(CheckpointError, match="missing"):
        load_checkpoint(tmp_path / "missing.pt")


def test_corrupt_and_missing_checkpoint(tmp_path):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(CheckpointError, match="not a readable"):
        get_registry().create("detector", "tdid", {"checkpoint": str(bad)})
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    torch.save([1, 2, 3], tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match="expected a dict"):
        load_checkpoint(tmp_path / "list.pt")


def test_missing_torch_gives_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch → ImportError
    with pytest.raises(MissingExtraError, match=r'pip install "avskit\[tdid\]"'):
        get_registry().create("detector", "tdid")


def test_detector_on_frames(tmp_path):
    s = tiny_scene(seed=0, width=160, height=90)
    torch.manual_seed(0)
    p = save_checkpoint(TDID(dict(TINY, image_width=160)), tmp_path / "ck.pt")
    det = get_registry().create("detector", "tdid", {"checkpoint": str(p), "min_score": "0"})
    t = s.targets[1]
    det.reset(s, t, np.random.default_rng(0))
    dets = det.detect(s, 0, t)
    assert 0 < len(dets) <= det.options.max_detections
    for d in dets:
        assert 0 <= d.box[0] <= d.box[2] <= s.camera.width and 0 <= d.box[1] <= d.box[3] <= s.camera.height
        assert d.point is None and d.instance_id == 1
    with pytest.raises(AvskitError, match="has no frames"):
        det.reset(tiny_scene(frames=False), t, np.random.default_rng(0))


@pytest.mark.skipif(not DEFAULT_CHECKPOINT.is_file(), reason="shipped checkpoint not built")
def test_shipped_checkpoint_loads():
    det = get_registry().create("detector", "tdid")
    assert det.model.config["backbone"] == "small"
    assert TDIDDetector.default_f1 is None or 0 < TDIDDetector.default_f1 <= 1
    assert DEFAULT_CHECKPOINT.stat().st_size < 8e6
