import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch")

from export.onnx_export import export_model, fold_batchnorm  # noqa: E402
from export.parity import compare  # noqa: E402
from export.rewrites import convtranspose_to_subpixel, upsample_heads_in_phase_space  # noqa: E402
from models.checkpoint import TorchPredictor, file_sha256, load_model  # noqa: E402
from models.evaluation import evaluate  # noqa: E402
from models.modelinfo import ModelInfo, read_metadata  # noqa: E402
from service.cli import main as grasp  # noqa: E402
from service.engine import OnnxEngine  # noqa: E402
from tests.conftest import DEFAULT_CHECKPOINT, DEFAULT_INT8, DEFAULT_ONNX, require  # noqa: E402


@pytest.mark.data
def test_fp32_parity_on_real_frames(random_checkpoint, random_onnx, cornell_scenes):
    report = compare(
        TorchPredictor.from_checkpoint(random_checkpoint),
        OnnxEngine.from_path(random_onnx, ["cpu"]),
        cornell_scenes[::8],
    )
    # Random weights give near-flat quality maps whose peaks tie to 1e-7, so only the raw maps are
    # compared here; decoded-grasp identity is checked on the trained model below.
    assert all(v <= 1e-4 for v in report.max_abs.values()), report.max_abs


@pytest.mark.data
def test_shipped_model_parity_with_its_checkpoint(cornell_scenes):
    ckpt, onnx_path = require(DEFAULT_CHECKPOINT), require(DEFAULT_ONNX)
    report = compare(
        TorchPredictor.from_checkpoint(ckpt), OnnxEngine.from_path(onnx_path, ["cpu"]), cornell_scenes[::8]
    )
    assert report.ok(1e-4), report
    assert read_metadata(onnx_path)["checkpoint_sha256"] == file_sha256(ckpt)


def test_metadata_round_trip(random_checkpoint, random_onnx):
    _, info, _ = load_model(random_checkpoint)
    props = read_metadata(random_onnx)
    back = ModelInfo.from_metadata(props)
    assert back.spec == info.spec and back.jaw_fraction == info.jaw_fraction
    assert back.version == "0.0.1" and back.checkpoint_sha256 == file_sha256(random_checkpoint)
    spec = json.loads(props["input"])
    assert spec["shape"] == [1, 4, "height", "width"] and spec["name"] == "input" and "normalisation" in spec
    assert spec["trained_size"] == 224 and spec["size_multiple"] == 8
    engine = OnnxEngine.from_path(random_onnx, ["cpu"])
    assert engine.info == back
    m = onnx.load(str(random_onnx))
    assert m.opset_import[0].version == 17
    assert [i.name for i in m.graph.input] == ["input"]
    assert [o.name for o in m.graph.output] == ["quality", "cos2", "sin2", "width"]


def test_batchnorm_is_folded_into_every_convolution(random_onnx, random_checkpoint, tmp_path):
    ops = [n.op_type for n in onnx.load(str(random_onnx)).graph.node]
    # The full-resolution upsampler runs as a 2x2 Conv on phase images; the two coarser ones stay.
    assert "BatchNormalization" not in ops and ops.count("ConvTranspose") == 2 and "DepthToSpace" in ops
    model, info, _ = load_model(random_checkpoint)
    sub = export_model(model, info, tmp_path / "subpixel.onnx", subpixel=True)
    sub_ops = {n.op_type for n in onnx.load(str(sub)).graph.node}
    assert "ConvTranspose" not in sub_ops and "DepthToSpace" in sub_ops


@pytest.mark.parametrize(
    ("cin", "cout", "k", "s", "p"), [(8, 6, 4, 2, 1), (5, 7, 9, 1, 4), (3, 4, 3, 1, 1), (4, 4, 6, 2, 2)]
)
def test_transposed_convolution_rewrite_is_exact(tmp_path, cin, cout, k, s, p):
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.ConvTranspose2d(cin, cout, k, s, p), torch.nn.ReLU()).eval()
    x = torch.randn(1, cin, 13, 11)
    path = tmp_path / "t.onnx"
    torch.onnx.export(model, (x,), str(path), dynamo=False, opset_version=17, input_names=["x"], output_names=["y"])
    rewritten = convtranspose_to_subpixel(onnx.load(str(path)))
    assert "ConvTranspose" not in {n.op_type for n in rewritten.graph.node}
    y = ort.InferenceSession(rewritten.SerializeToString(), providers=["CPUExecutionProvider"]).run(
        None, {"x": x.numpy()}
    )[0]
    assert np.abs(y - model(x).detach().numpy()).max() < 1e-5


def test_batchnorm_folding_is_exact(random_checkpoint):
    model, _, _ = load_model(random_checkpoint)
    folded = fold_batchnorm(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    x = torch.randn(2, 4, 224, 224)
    with torch.inference_mode():
        for a, b in zip(model(x), folded(x), strict=True):
            assert (a - b).abs().max() < 1e-4


def test_dynamic_batch_export(random_checkpoint, tmp_path):
    model, info, _ = load_model(random_checkpoint)
    path = export_model(model, info, tmp_path / "dyn.onnx", dynamic_batch=True)
    engine = OnnxEngine.from_path(path, ["cpu"])
    assert engine.fixed_batch is None
    q, *_ = engine.predict(np.zeros((3, 4, 224, 224), np.float32))
    assert q.shape == (3, 224, 224)


def test_any_size_export_runs_a_whole_table_and_matches_torch(random_checkpoint, tmp_path):
    """The default export takes any multiple of 8 (the table view); --fixed-size keeps 224 x 224."""
    model, info, _ = load_model(random_checkpoint)
    engine = OnnxEngine.from_path(export_model(model, info, tmp_path / "any.onnx"), ["cpu"])
    assert engine.any_size
    x = np.random.default_rng(0).normal(size=(1, 4, 272, 360)).astype(np.float32)
    maps = engine.predict(x)
    with torch.inference_mode():
        reference = [h[:, 0].numpy() for h in model(torch.from_numpy(x))]
    assert all(m.shape == (1, 272, 360) and np.abs(m - r).max() < 1e-4 for m, r in zip(maps, reference, strict=True))
    fixed = OnnxEngine.from_path(export_model(model, info, tmp_path / "fixed.onnx", dynamic_size=False), ["cpu"])
    assert not fixed.any_size and fixed.input_shape == [1, 4, 224, 224]
    assert json.loads(read_metadata(tmp_path / "fixed.onnx")["input"])["shape"] == [1, 4, 224, 224]


def test_opset_outside_tensorrt_range_is_refused(random_checkpoint, tmp_path):
    model, info, _ = load_model(random_checkpoint)
    with pytest.raises(ValueError, match="TensorRT"):
        export_model(model, info, tmp_path / "x.onnx", opset=19)


@pytest.mark.data
@pytest.mark.slow
def test_export_cli_fp32_int8_and_triton(random_checkpoint, cornell_root, tmp_path, capsys):
    fp32, int8, repo = tmp_path / "m.onnx", tmp_path / "m-int8.onnx", tmp_path / "triton"
    # Parity (which includes identical decoded grasps) is judged on the trained checkpoint: a
    # random model's near-flat quality maps tie between peaks to 1e-7.
    shipped = require(DEFAULT_CHECKPOINT)
    assert grasp(f"export --checkpoint {shipped} --calib {cornell_root} --calib-frames 8 --out {fp32}".split()) == 0
    printed = capsys.readouterr().out
    assert '"view": "object"' in printed and '"view": "table"' in printed  # any-size files: both views checked
    assert printed.count('"grasps_identical": "8/8"') == 2
    common = f"export --checkpoint {random_checkpoint} --calib {cornell_root} --calib-frames 8"
    assert grasp(f"{common} --out {int8} --int8 --no-parity --triton {repo}".split()) == 0
    ops = {n.op_type for n in onnx.load(str(int8)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    props = read_metadata(int8)
    assert "int8" in props["quantization"] and props["name"] == "rescnn-random"
    config = (repo / "rescnn_grasp" / "config.pbtxt").read_text()
    assert 'backend: "onnxruntime"' in config and '"tensorrt"' in config and "FP16" in config
    assert (repo / "rescnn_grasp" / "1" / "model.onnx").exists()


@pytest.mark.data
def test_shipped_int8_model_loads_and_its_grasps_pass_the_metric(cornell_scenes):
    int8 = OnnxEngine.from_path(require(DEFAULT_INT8), ["cpu"])
    fp32 = OnnxEngine.from_path(require(DEFAULT_ONNX), ["cpu"])
    assert "int8" in int8.session.get_modelmeta().custom_metadata_map["quantization"]
    scenes = cornell_scenes[::3]
    r8, r32 = evaluate(int8, scenes), evaluate(fp32, scenes)
    # A broken quantization lands near 0 %; the shipped fp32 and INT8 files both get 24/27 of
    # these (their training) scenes.
    assert r8.accuracy >= 0.75, r8.summary()["failed"]
    assert r8.accuracy >= r32.accuracy - 0.1


def test_phase_space_heads_rewrite_is_exact_and_leaves_other_graphs_alone(random_checkpoint, tmp_path):
    model, info, _ = load_model(random_checkpoint)
    raw = onnx.load(str(export_model(model, info, tmp_path / "raw.onnx", optimise=False)))
    assert upsample_heads_in_phase_space(raw).graph.node == raw.graph.node  # BatchNorm sits in the pattern's way
    folded = fold_batchnorm(model)
    x = torch.randn(1, 4, 224, 224)
    path = tmp_path / "folded.onnx"
    torch.onnx.export(
        folded,
        (x,),
        str(path),
        dynamo=False,
        opset_version=17,
        input_names=["input"],
        output_names=["quality", "cos2", "sin2", "width"],
    )
    plain = onnx.load(str(path))
    fast = upsample_heads_in_phase_space(plain)
    assert sum(n.op_type == "ConvTranspose" for n in fast.graph.node) == 2

    def run(m: onnx.ModelProto) -> list[np.ndarray]:
        session = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
        return session.run(None, {"input": x.numpy()})

    for a, b in zip(run(plain), run(fast), strict=True):
        assert np.abs(a - b).max() < 1e-5


def test_parity_accepts_a_tie_on_a_plateau_and_nothing_else():
    from export.parity import _same_or_tied
    from models.geometry import Grasp
    from models.preprocess import Prepared

    quality = np.zeros((224, 224), np.float32)
    quality[100:103, 100] = 0.999995  # a saturated flat top, three pixels tall
    identity = Prepared(np.zeros((4, 224, 224), np.float32), np.array([[1.0, 0, 0], [0, 1.0, 0]]))
    ref = Grasp((100.0, 100.0), 0.3, 40.0, 12.0, quality=0.99998)
    assert _same_or_tied(ref, Grasp((100.0, 102.0), 0.3, 40.0, 12.0, quality=0.99998), quality, identity)
    assert not _same_or_tied(ref, Grasp((100.0, 110.0), 0.3, 40.0, 12.0, quality=0.99998), quality, identity)
    assert not _same_or_tied(ref, Grasp((100.0, 102.0), 0.3, 40.0, 12.0, quality=0.9), quality, identity)
