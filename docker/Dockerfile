# Cube-3 render server. Build from the repository root:
#   docker build -f docker/Dockerfile -t cube3 .
# Stage 1 builds the wheel (C++ core + generated gRPC code) and the health probe;
# stage 2 is a slim runtime with a non-root user.
FROM python:3.11-slim-bookworm AS build
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends cmake ninja-build g++ golang-go git ca-certificates libhwy-dev libdeflate-dev \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN pip install --no-cache-dir "build==1.2.2" \
 && python -m build --wheel --outdir /wheels . \
 && GOBIN=/wheels/bin go install github.com/grpc-ecosystem/grpc-health-probe@v0.4.57

FROM python:3.11-slim-bookworm AS runtime
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgomp1 libgl1 libxrender1 libhwy1 libdeflate0 \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --create-home --uid 10001 cube3
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl \
 && install -m 0755 /wheels/bin/grpc-health-probe /usr/local/bin/grpc_health_probe \
 && rm -rf /wheels
USER 10001
WORKDIR /home/cube3
EXPOSE 50051 8080
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["grpc_health_probe", "-addr=127.0.0.1:50051"]
ENTRYPOINT ["cube3"]
CMD ["serve", "--host", "0.0.0.0", "--port", "50051"]
