from pathlib import Path

import pytest
from pydantic import ValidationError

from service.providers import ProviderConfig, resolve_providers
from service.settings import Settings

JETSON = ["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"]


def test_settings_build_the_tensorrt_configuration(monkeypatch, tmp_path):
    monkeypatch.setenv("GRASP_PROVIDERS", "tensorrt, cuda, cpu")
    monkeypatch.setenv("GRASP_TRT_CACHE_DIR", str(tmp_path / "trt"))
    monkeypatch.setenv("GRASP_TRT_WORKSPACE_BYTES", str(1 << 30))
    monkeypatch.setenv("GRASP_TRT_FP16", "false")
    cfg = Settings().provider_config()
    plan = resolve_providers(cfg, available=JETSON)
    names = [p for p, _ in plan.providers]
    assert names == JETSON and plan.skipped == []
    trt = plan.providers[0][1]
    assert trt["trt_fp16_enable"] == "False"
    assert trt["trt_engine_cache_enable"] == "True" and trt["trt_timing_cache_enable"] == "True"
    assert trt["trt_engine_cache_path"] == str(tmp_path / "trt") == trt["trt_timing_cache_path"]
    assert trt["trt_max_workspace_size"] == str(1 << 30)
    assert (tmp_path / "trt").is_dir()


def test_fallback_when_tensorrt_and_cuda_are_absent(caplog):
    plan = resolve_providers(ProviderConfig(), available=["CPUExecutionProvider"])
    assert [p for p, _ in plan.providers] == ["CPUExecutionProvider"]
    assert len(plan.skipped) == 2
    assert "TensorrtExecutionProvider is not available" in caplog.text


def test_cpu_is_always_the_last_resort():
    plan = resolve_providers(ProviderConfig(order=("cuda",)), available=["CPUExecutionProvider"])
    assert [p for p, _ in plan.providers] == ["CPUExecutionProvider"]


def test_required_provider_missing_is_an_error():
    with pytest.raises(RuntimeError, match="required execution provider TensorrtExecutionProvider"):
        resolve_providers(ProviderConfig(required="tensorrt"), available=["CPUExecutionProvider"])


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"GRASP_PROVIDERS": "tpu"}, "providers"),
        ({"GRASP_PROVIDERS": "cpu", "GRASP_REQUIRE_PROVIDER": "cuda"}, "not in the provider order"),
        ({"GRASP_TRT_WORKSPACE_BYTES": "12"}, "trt_workspace_bytes"),
        ({"GRASP_PORT": "99999"}, "port"),
        ({"GRASP_MAX_CONCURRENCY": "0"}, "max_concurrency"),
    ],
)
def test_invalid_settings_are_refused_once_with_the_reason(monkeypatch, env, message):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    with pytest.raises(ValidationError, match=message):
        Settings()


def test_defaults_serve_the_shipped_model():
    s = Settings()
    assert s.model_path == Path(__file__).resolve().parents[2] / "models" / "weights" / "rescnn-cornell.onnx"
    assert s.host == "127.0.0.1" and s.api_key is None and s.cors_origins == []
    assert s.budget_ms == 109.0
