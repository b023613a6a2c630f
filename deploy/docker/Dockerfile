# syntax=docker/dockerfile:1.7
# MeshPad images: one build stage compiles every binary, one runtime stage per variant (cpu:
# Mesa's lavapipe software Vulkan; gpu: the NVIDIA Vulkan driver the container toolkit mounts),
# and one target per image. The build context is the repository root:
#
#   docker build -f deploy/docker/Dockerfile --target addition --build-arg VARIANT=cpu \
#       -t meshpad/addition:0.1.0-cpu .
#
# Targets: addition, deletion, orchestrator, cli. Deploy/docker/Dockerfile.dockerignore keeps
# target/ and other local state out of the context.

ARG RUST_VERSION=1.95
ARG DEBIAN_SUITE=bookworm
ARG VARIANT=cpu

# ---- build: release binaries from the committed Cargo.lock
FROM rust:${RUST_VERSION}-${DEBIAN_SUITE} AS builder
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked \
        -p meshpad-addition -p meshpad-deletion -p meshpad-orchestrator -p meshpad-cli \
 && mkdir -p /out \
 && cp target/release/meshpad-addition target/release/meshpad-deletion \
       target/release/meshpad-orchestrator target/release/meshpad /out/ \
 && strip --strip-debug /out/*

# ---- runtime, CPU: lavapipe so the Vulkan loader finds a (software) device
FROM debian:${DEBIAN_SUITE}-slim AS runtime-cpu
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates libvulkan1 mesa-vulkan-drivers \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --gid 10001 meshpad \
 && useradd --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin meshpad
# Mesa writes its shader cache under XDG_CACHE_HOME; the root filesystem is read-only in the
# pods, /tmp is an emptyDir.
ENV XDG_RUNTIME_DIR=/tmp XDG_CACHE_HOME=/tmp/cache
USER 10001:10001

# ---- runtime, GPU: the Vulkan loader and an ICD file naming the NVIDIA driver library, which
# the NVIDIA container toolkit mounts when the graphics capability is asked for
FROM debian:${DEBIAN_SUITE}-slim AS runtime-gpu
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates libvulkan1 libglvnd0 libegl1 \
        libx11-6 libxext6 \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --gid 10001 meshpad \
 && useradd --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin meshpad
COPY deploy/docker/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json
ENV NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,graphics,utility \
    XDG_RUNTIME_DIR=/tmp XDG_CACHE_HOME=/tmp/cache
USER 10001:10001

# ---- the images
FROM runtime-${VARIANT} AS addition
COPY --from=builder /out/meshpad-addition /usr/local/bin/meshpad-addition
COPY models/addition /models/addition
EXPOSE 50051 9090
ENTRYPOINT ["/usr/local/bin/meshpad-addition"]
CMD ["--listen", "0.0.0.0:50051", "--metrics-listen", "0.0.0.0:9090", "--models", "/models"]

FROM runtime-${VARIANT} AS deletion
COPY --from=builder /out/meshpad-deletion /usr/local/bin/meshpad-deletion
COPY models/deletion /models/deletion
EXPOSE 50052 9090
ENTRYPOINT ["/usr/local/bin/meshpad-deletion"]
CMD ["--listen", "0.0.0.0:50052", "--metrics-listen", "0.0.0.0:9090", "--models", "/models"]

FROM runtime-${VARIANT} AS orchestrator
COPY --from=builder /out/meshpad-orchestrator /usr/local/bin/meshpad-orchestrator
# The library (the training corpus's shapes: generation candidates and the reranking's prior);
# the orchestrator holds no model weights.
COPY models/library /models/library
EXPOSE 50050 9090
ENTRYPOINT ["/usr/local/bin/meshpad-orchestrator"]
CMD ["--listen", "0.0.0.0:50050", "--metrics-listen", "0.0.0.0:9090", "--library", "/models/library/library.safetensors"]

# The meshpad command: a client of the services (the batch Job), or in process on the baked-in
# models.
FROM runtime-${VARIANT} AS cli
COPY --from=builder /out/meshpad /usr/local/bin/meshpad
COPY models/addition /models/addition
COPY models/deletion /models/deletion
COPY models/library /models/library
ENV MESHPAD_MODELS=/models
ENTRYPOINT ["/usr/local/bin/meshpad"]
CMD ["--help"]
