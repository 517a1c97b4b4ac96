# syntax=docker/dockerfile:1
# Two targets:
#   docker build --target jetson -t rescnn-grasp:jetson .   # Jetson Orin/Xavier, JetPack 6 (L4T r36), TensorRT EP
#   docker build --target cpu    -t rescnn-grasp:cpu .      # any x86-64/arm64 host, CPU EP
# The serving image carries onnxruntime, numpy, OpenCV and the web stack; never torch.

ARG PYTHON_IMAGE=python:3.11-slim-bookworm
ARG L4T_IMAGE=nvcr.io/nvidia/l4t-jetpack:r36.4.0
# onnxruntime-gpu built for JetPack 6 (CUDA 12.6, TensorRT 10), from NVIDIA's Jetson AI Lab index.
ARG JETSON_ORT_VERSION=1.20.0
ARG JETSON_PIP_INDEX=https://pypi.jetson-ai-lab.dev/jp6/cu126

# ---------------------------------------------------------------- the project's files, once
FROM scratch AS source
COPY pyproject.toml README.md /src/
COPY models /src/models
COPY export /src/export
COPY service /src/service
COPY benchmarks /src/benchmarks

# ---------------------------------------------------------------- CPU
FROM ${PYTHON_IMAGE} AS cpu
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    GRASP_HOST=0.0.0.0 GRASP_PORT=8000 GRASP_PROVIDERS=cpu
WORKDIR /app
COPY --from=source /src ./
RUN pip install --no-cache-dir . \
 && python -c "import service.app, onnxruntime, cv2; import sys; assert 'torch' not in sys.modules" \
 && useradd --create-home --uid 10001 grasp
USER 10001
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=3s --start-period=30s --retries=3 \
  CMD ["python", "-c", "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2).status != 200)"]
CMD ["grasp", "serve"]

# ---------------------------------------------------------------- Jetson (JetPack 6)
FROM ${L4T_IMAGE} AS jetson
ARG JETSON_ORT_VERSION
ARG JETSON_PIP_INDEX
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    GRASP_HOST=0.0.0.0 GRASP_PORT=8000 \
    GRASP_PROVIDERS=tensorrt,cuda,cpu GRASP_REQUIRE_PROVIDER=tensorrt \
    GRASP_TRT_FP16=true GRASP_TRT_CACHE_DIR=/var/cache/grasp/tensorrt
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3-pip=22.0.2+dfsg-1ubuntu0.5 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY --from=source /src ./
# The Jetson build of onnxruntime-gpu first, so `pip install .` finds onnxruntime satisfied by it.
RUN pip3 install --no-cache-dir --extra-index-url "${JETSON_PIP_INDEX}" "onnxruntime-gpu==${JETSON_ORT_VERSION}" \
 && pip3 install --no-cache-dir --no-deps . \
 && pip3 install --no-cache-dir "numpy<2" "opencv-python-headless>=4.9,<5" "fastapi>=0.115,<1" "uvicorn>=0.30,<1" \
      "python-multipart>=0.0.18,<0.1" "pydantic>=2.7,<3" "pydantic-settings>=2.3,<3" "prometheus-client>=0.20,<1" \
      "httpx>=0.27,<1" "tqdm>=4.66,<5" \
 && python3 -c "import onnxruntime as ort; p = ort.get_available_providers(); assert 'TensorrtExecutionProvider' in p, p" \
 && useradd --create-home --uid 10001 grasp \
 && mkdir -p /var/cache/grasp/tensorrt && chown grasp /var/cache/grasp/tensorrt
# TensorRT engines and timing caches persist here: the first start builds them (minutes), later ones load them.
VOLUME ["/var/cache/grasp/tensorrt"]
USER 10001
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=3s --start-period=600s --retries=3 \
  CMD ["python3", "-c", "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2).status != 200)"]
CMD ["grasp", "serve"]
