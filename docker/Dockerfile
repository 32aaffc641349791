# fusiond on Debian 12. Build from the repository root:
#   docker build -f docker/Dockerfile -t fusiond .
# The builder stage runs the project's own setup.sh (the README's steps: the same Debian
# packages, npm ci of the dashboard's three.js, CMake + Ninja Release build); the runtime stage
# holds fusiond, fusion, the dashboard and only the shared libraries they load, with Mesa's
# lavapipe as the Vulkan driver. docker/README.md: GPU (NVIDIA), Kinect (USB), compose.

FROM debian:12 AS build
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /src
COPY . .
# setup.sh installs what is missing (apt-get, as root here), runs npm ci in server/web and builds
# into build/. JOBS bounds the parallel compile (OpenMesh and the shaders are heavy).
ARG JOBS=4
RUN JOBS=${JOBS} bash setup.sh \
 && strip build/fusiond build/fusion

FROM debian:12-slim
ENV DEBIAN_FRONTEND=noninteractive
# Runtime libraries of fusiond/fusion (ldd; libpq5 for --store postgresql://), the Vulkan loader with Mesa's drivers (lavapipe),
# vulkan-tools for `vulkaninfo` when debugging a GPU, curl for the health check.
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends \
      libvulkan1 mesa-vulkan-drivers vulkan-tools libusb-1.0-0 libpng16-16 libjpeg62-turbo \
      libsqlite3-0 libpq5 libcpp-httplib0.11 libstdc++6 curl ca-certificates \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/build/fusiond /src/build/fusion /usr/local/bin/
COPY --from=build /src/server/web /opt/fusiond/web
# The store (SQLite + frames + outputs) lives on a volume so scans survive the container.
VOLUME /data
EXPOSE 8080
# NVIDIA's container toolkit mounts its Vulkan ICD only when asked for graphics (docker/README.md).
ENV NVIDIA_DRIVER_CAPABILITIES=compute,utility,graphics
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
  CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
# Bound to every interface inside the container: publish the port only where it should be
# reachable (docker run -p 127.0.0.1:8080:8080 ...).
ENTRYPOINT ["fusiond", "--listen", "0.0.0.0:8080", "--data", "/data", "--web", "/opt/fusiond/web"]
