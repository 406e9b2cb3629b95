# mlin: one image with the three binaries (mlin_coordinator, mlin_worker,
# mlinctl). Multi-stage: a build stage with the -dev packages, a runtime stage
# with only the runtime libraries, run as a non-root user.
#
#   docker build -t mlin -f deploy/Dockerfile .
#
# MLIN_ARCH is -march for the code outside the kernels (x86-64-v2 runs on any
# x86-64 machine since ~2009). It does not change the numbers: the float
# kernels are compiled for AVX-512, AVX2 + FMA and portable C++ inside every
# build and chosen at run time, all with the same bits (numerics version 2,
# common/evolution/numerics.h), so this image, a `native` build and any other build of
# the same source serve one run together.
FROM debian:bookworm-slim AS build
ARG MLIN_ARCH=x86-64-v2
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y \
      --no-install-recommends build-essential cmake pkg-config \
      libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler libssl-dev \
      libeigen3-dev libabsl-dev libgoogle-glog-dev libmujoco-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY CMakeLists.txt ./
COPY common common
COPY proto proto
COPY wire wire
COPY http http
COPY worker worker
COPY coordinator coordinator
COPY analysis analysis
COPY tools tools
COPY bench bench
COPY tests tests
COPY python python
RUN cmake -S . -B /build -DCMAKE_BUILD_TYPE=Release -DMLIN_ARCH=${MLIN_ARCH} \
      -DMLIN_BUILD_TESTS=OFF -DMLIN_BUILD_BENCH=OFF \
    && cmake --build /build -j"$(nproc)" --target mlin_coordinator mlin_worker mlinctl mlin_eval \
    && strip /build/coordinator/mlin_coordinator /build/worker/mlin_worker \
             /build/tools/mlinctl /build/tools/mlin_eval

FROM debian:bookworm-slim
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y \
      --no-install-recommends libgrpc++1.51 libgrpc29 libprotobuf32 \
      libgoogle-glog0v6 libabsl20220623 libssl3 libmujoco2.2.2 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --create-home --home-dir /home/mlin mlin \
    && mkdir -p /runs && chown mlin:mlin /runs
COPY --from=build /build/coordinator/mlin_coordinator /build/worker/mlin_worker \
     /build/tools/mlinctl /build/tools/mlin_eval /usr/local/bin/
COPY configs /opt/mlin/configs
USER mlin
WORKDIR /home/mlin
ENV GLOG_logtostderr=1
# Workers listen on 50051, the coordinator on 50050; the check asks whichever
# answers (gRPC health service).
HEALTHCHECK --interval=5s --timeout=3s --start-period=5s --retries=3 \
  CMD mlinctl --timeout_s=2 --coordinator=127.0.0.1:50051 health \
      || mlinctl --timeout_s=2 --coordinator=127.0.0.1:50050 health
EXPOSE 50050 50051 8470
CMD ["mlin_worker", "--listen=0.0.0.0:50051"]
