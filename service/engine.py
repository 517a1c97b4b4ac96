"""The onnxruntime inference engine: one session, its metadata, the provider it really runs on.

No torch here: this is what the robot image runs.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnxruntime as ort

from models.modelinfo import ModelInfo
from models.pipeline import Maps
from models.signature import OUTPUT_NAMES
from service.errors import ModelLoadError
from service.providers import ProviderConfig, resolve_providers

__all__ = ["OnnxEngine"]

log = logging.getLogger(__name__)


class OnnxEngine:
    def __init__(self, session: ort.InferenceSession, info: ModelInfo, path: Path, sha256: str) -> None:
        self.session = session
        self.info = info
        self.path = path
        self.sha256 = sha256
        inp = session.get_inputs()[0]
        self.input_name = inp.name
        self.input_shape = list(inp.shape)
        self.fixed_batch = self.input_shape[0] if isinstance(self.input_shape[0], int) else None
        # A file exported with free height and width takes the table view (models.views.TableView).
        self.any_size = not any(isinstance(d, int) for d in self.input_shape[2:])
        self.provider = session.get_providers()[0]
        self.skipped_providers: list[str] = []
        self.quantization: str | None = None  # how an INT8 file was quantized (its metadata); None: float

    @classmethod
    def from_path(
        cls,
        path: Path,
        providers: list[str] | None = None,
        config: ProviderConfig | None = None,
        threads: int = 0,
    ) -> OnnxEngine:
        """Open ``path``; ``providers`` (short names) overrides the configured order."""
        path = Path(path)
        if not path.is_file():
            raise ModelLoadError(f"model file {path} does not exist")
        data = path.read_bytes()
        cfg = config or ProviderConfig()
        if providers:
            cfg = replace(cfg, order=tuple(providers), required=None)
        plan = resolve_providers(cfg)
        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        # Idle intra-op threads otherwise spin after each run, holding the cores that the next
        # frame's PNG decoding needs (measured: decode 18.6 -> 14.8 ms, inference unchanged).
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            session = ort.InferenceSession(
                data,
                sess_options=opts,
                providers=[p for p, _ in plan.providers],
                provider_options=[o for _, o in plan.providers],
            )
            meta = session.get_modelmeta().custom_metadata_map
            info = ModelInfo.from_metadata(meta)
        except ValueError as exc:
            raise ModelLoadError(f"model file {path}: {exc}") from exc
        except Exception as exc:  # onnxruntime raises its own untyped errors for corrupt files
            raise ModelLoadError(f"model file {path} is not a loadable ONNX model: {type(exc).__name__}") from exc
        engine = cls(session, info, path, hashlib.sha256(data).hexdigest())
        engine.skipped_providers = plan.skipped
        engine._check_io()
        engine.quantization = meta.get("quantization")
        log.info("loaded %s (%s %s) on %s", path.name, info.name, info.version, engine.provider)
        return engine

    def _check_io(self) -> None:
        names = [o.name for o in self.session.get_outputs()]
        spec = self.info.spec
        sides = self.input_shape[2:]
        square = sides == [spec.size, spec.size]
        if names != list(OUTPUT_NAMES) or self.input_shape[1] != spec.in_channels or not (square or self.any_size):
            raise ModelLoadError(
                f"model file {self.path}: expected input [N, {spec.in_channels}, {spec.size}, {spec.size}] (or any "
                f"height and width) and outputs {list(OUTPUT_NAMES)}, got {self.input_shape} and {names}"
            )

    def predict(self, batch: np.ndarray) -> Maps:
        """Run a ``(N, C, S, S)`` batch; a fixed-batch file is run one sample at a time."""
        x = np.ascontiguousarray(batch, dtype=np.float32)
        step = self.fixed_batch or len(x)
        parts = [self.session.run(None, {self.input_name: x[i : i + step]}) for i in range(0, len(x), step)]
        return tuple(np.concatenate([p[k] for p in parts])[:, 0] for k in range(4))  # type: ignore[return-value]

    def warmup(self, runs: int = 3, shapes: list[tuple[int, int]] | None = None) -> None:
        """Run every input ``shapes`` (H, W) a request will bring (default: the trained square) ``runs``
        times: a first run of a shape allocates its buffers (and, on TensorRT, builds its engine)."""
        spec = self.info.spec
        for h, w in shapes or [(spec.size, spec.size)]:
            x = np.zeros((self.fixed_batch or 1, spec.in_channels, h, w), np.float32)
            for _ in range(runs):
                self.session.run(None, {self.input_name: x})
