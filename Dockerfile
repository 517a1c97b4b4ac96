# syntax=docker/dockerfile:1
# Two targets:
#   docker build --target jetson -t rescnn-grasp:jetson .   # Jetson Orin/Xavier, JetPack 6 (L4T r36), TensorRT EP
#   docker build --target cpu    -t rescnn-grasp:cpu .      # x86-64 host, CPU EP (pinned for linux x86_64)
# `make wheelhouse` first makes the cpu build offline; `make image-test` builds and smoke-tests it.
# The serving image carries onnxruntime, numpy, OpenCV and the web stack; never torch.

ARG PYTHON_IMAGE=python:3.11-slim-bookworm
ARG L4T_IMAGE=nvcr.io/nvidia/l4t-jetpack:r36.4.0
# onnxruntime-gpu built for JetPack 6 (CUDA 12.6, TensorRT 10), from NVIDIA's Jetson AI Lab index; its
# version is pinned in requirements/serve-jetson.txt.
ARG JETSON_PIP_INDEX=https://pypi.jetson-ai-lab.dev/jp6/cu126
# Cyclone DDS for `grasp ros2`: no aarch64 wheel of the Python binding exists, so the Jetson image
# builds the C library and the binding from source, at the version the cpu image's wheel has.
ARG CYCLONEDDS_VERSION=11.0.1

# ---------------------------------------------------------------- the project's files, once
# .dockerignore keeps build leftovers, caches, tests and the .pt checkpoint out of the context.
FROM scratch AS source
COPY pyproject.toml README.md /src/
COPY requirements /src/requirements
COPY models /src/models
COPY export /src/export
COPY service /src/service
COPY benchmarks /src/benchmarks

# ---------------------------------------------------------------- CPU: build the virtualenv
# Everything is installed from the pinned lock (requirements/serve-cpu.txt, `make lock`) with
# --no-deps, and `pip check` proves the lock is closed. With wheels in ./wheelhouse (`make
# wheelhouse`) nothing is fetched: --no-index, so `podman build --network=none` works.
FROM ${PYTHON_IMAGE} AS cpu-build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONDONTWRITEBYTECODE=1
WORKDIR /src
COPY --from=source /src ./
RUN --mount=type=bind,source=wheelhouse,target=/wheelhouse \
    if ls /wheelhouse/*.whl >/dev/null 2>&1; then \
      echo "installing from the wheelhouse, no network"; set -- --no-index --find-links /wheelhouse; \
    else \
      echo "no wheelhouse: installing the same pins from the index"; set --; \
    fi \
 && python -m venv /opt/venv \
 && /opt/venv/bin/pip install "$@" --no-deps -r requirements/build.txt \
 && /opt/venv/bin/pip wheel "$@" --no-deps --no-build-isolation --wheel-dir /tmp/dist . \
 && /opt/venv/bin/pip install "$@" --no-deps --no-compile -r requirements/serve-cpu.txt /tmp/dist/rescnn_grasp-*.whl \
 && /opt/venv/bin/pip check \
 && /opt/venv/bin/pip uninstall --yes --quiet setuptools pip
# What the service never loads (measured in the README): test suites and numpy's test modules,
# onnxruntime's C-API library (the Python binding carries its own copy) and its offline tools
# (quantization, transformers), f2py, type stubs, and DWARF debug info in extension modules
# (uvloop ships 12 MB of it; requirements/strip_debug.py, as the slim base has no binutils).
WORKDIR /opt/venv/lib/python3.11/site-packages
RUN find . -depth -type d -name tests -exec rm -rf {} + \
 && find . -name "*.pyi" -delete \
 && rm -rf onnxruntime/capi/libonnxruntime.so.* onnxruntime/quantization onnxruntime/transformers \
      onnxruntime/tools numpy/f2py numpy/distutils numpy/_core/_simd.* numpy/_core/_*_tests.* \
 && rm -f /opt/venv/bin/f2py /opt/venv/bin/numpy-config \
 && find . -name "*.so*" -type f -exec /opt/venv/bin/python -I /src/requirements/strip_debug.py {} +
# Bytecode only for the modules `grasp serve` imports (the app, uvicorn's loop and protocol, the
# engine), hash-checked so the copy into the next stage cannot make it stale; the rest of the
# third-party code (never imported when serving) stays source only.
RUN /opt/venv/bin/python -I -c "import py_compile as c, sys, uvicorn, python_multipart, service.server, \
service.healthcheck; uvicorn.Config('service.app:create_app', factory=True).load(); \
[c.compile(f, invalidation_mode=c.PycInvalidationMode.UNCHECKED_HASH) for m in list(sys.modules.values()) \
if (f := getattr(m, '__file__', None) or '').startswith('/opt/venv/') and f.endswith('.py')]"

# ---------------------------------------------------------------- CPU: the image
FROM ${PYTHON_IMAGE} AS cpu
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PATH=/opt/venv/bin:$PATH \
    GRASP_HOST=0.0.0.0 GRASP_PORT=8000 GRASP_PROVIDERS=cpu
RUN useradd --create-home --uid 10001 grasp
COPY --from=cpu-build /opt/venv /opt/venv
USER 10001
WORKDIR /home/grasp
# The installed package, imported away from any source tree, serves without torch. (onnxruntime's
# import writes a device id under ~/.cache: not baked into the image.)
RUN python -c "import sys, service.app, service.ros2.bridge, onnxruntime, cv2; \
assert service.__file__.startswith('/opt/venv/'), service.__file__; assert 'torch' not in sys.modules; \
from models.shipped import SHIPPED_ONNX; assert SHIPPED_ONNX.is_file(), SHIPPED_ONNX" \
 && rm -rf /home/grasp/.cache
EXPOSE 8000
# `docker stop` waits 10 s before SIGKILL; the service drains within GRASP_SHUTDOWN_TIMEOUT_S (5 s) + 1 s.
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=15s --timeout=3s --start-period=30s --retries=3 CMD ["python", "-m", "service.healthcheck"]
CMD ["grasp", "serve"]

# ---------------------------------------------------------------- Jetson: Cyclone DDS from source
# The C library (libddsc, installed to /opt/cyclonedds) and the Python binding's wheel built against
# it (CYCLONEDDS_HOME); the runtime stage copies both and none of the compilers.
FROM ${L4T_IMAGE} AS cyclone-build
ARG CYCLONEDDS_VERSION
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# The compilers stay in this stage (nothing of them reaches the image), so they are not pinned: what
# is pinned is the Cyclone DDS source tag they build.
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends cmake g++ git python3-dev python3-pip python3-venv \
 && rm -rf /var/lib/apt/lists/*
RUN git clone --depth 1 --branch "${CYCLONEDDS_VERSION}" https://github.com/eclipse-cyclonedds/cyclonedds.git /tmp/cyclonedds \
 && cmake -S /tmp/cyclonedds -B /tmp/cyclonedds/build -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/opt/cyclonedds \
      -DBUILD_EXAMPLES=OFF -DBUILD_TESTING=OFF -DENABLE_SSL=OFF -DENABLE_SECURITY=OFF -DENABLE_SHM=OFF \
 && cmake --build /tmp/cyclonedds/build --target install --parallel \
 && CYCLONEDDS_HOME=/opt/cyclonedds pip3 wheel --no-cache-dir --no-deps --no-binary cyclonedds \
      --wheel-dir /wheels "cyclonedds==${CYCLONEDDS_VERSION}"

# ---------------------------------------------------------------- Jetson (JetPack 6)
FROM ${L4T_IMAGE} AS jetson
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
COPY --from=cyclone-build /opt/cyclonedds /opt/cyclonedds
COPY --from=cyclone-build /wheels /tmp/wheels
ENV CYCLONEDDS_HOME=/opt/cyclonedds LD_LIBRARY_PATH=/opt/cyclonedds/lib
# The pinned serving set (requirements/serve-jetson.txt, `make lock`): onnxruntime-gpu from the
# Jetson index, the rest from PyPI, then the project without dependencies. (No `pip check`: the
# L4T base carries Ubuntu's own Python packages, which it would judge too; the import check below
# catches a pin missing from the lock.)
RUN pip3 install --no-cache-dir --extra-index-url "${JETSON_PIP_INDEX}" --no-deps -r requirements/serve-jetson.txt \
 && pip3 install --no-cache-dir --no-deps /tmp/wheels/cyclonedds-*.whl . \
 && rm -rf /tmp/wheels \
 && python3 -c "import cyclonedds.domain as d; d.DomainParticipant(0)" \
 && python3 -c "import onnxruntime as ort; p = ort.get_available_providers(); assert 'TensorrtExecutionProvider' in p, p" \
 && python3 -I -c "import sys, service.app, service.ros2.bridge; \
assert not service.__file__.startswith('/app/'), service.__file__; assert 'torch' not in sys.modules" \
 && useradd --create-home --uid 10001 grasp \
 && mkdir -p /var/cache/grasp/tensorrt && chown grasp /var/cache/grasp/tensorrt
# TensorRT engines and timing caches persist here: the first start builds them (minutes), later ones load them.
VOLUME ["/var/cache/grasp/tensorrt"]
USER 10001
EXPOSE 8000
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=15s --timeout=3s --start-period=600s --retries=3 CMD ["python3", "-m", "service.healthcheck"]
CMD ["grasp", "serve"]
