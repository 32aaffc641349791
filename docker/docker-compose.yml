# docker compose -f docker/docker-compose.yml up -d          fusiond on lavapipe (CPU)
# docker compose -f docker/docker-compose.yml --profile nvidia up -d fusiond-nvidia
#                                                           the same on an NVIDIA GPU
# The dashboard is then at http://127.0.0.1:8080/ (published on loopback only).
services:
  fusiond:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: fusiond
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - fusiond-data:/data
    # A Kinect v1 on USB: pass the bus (the host's udev rule still decides the permissions,
    # server/ingest/kinect/README.md). Remove these two lines on machines without USB.
    devices:
      - /dev/bus/usb:/dev/bus/usb
    restart: unless-stopped
    stop_grace_period: 30s   # SIGTERM puts running jobs back in the queue

  fusiond-nvidia:
    profiles: [nvidia]
    image: fusiond
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - fusiond-data:/data
    environment:
      NVIDIA_DRIVER_CAPABILITIES: compute,utility,graphics
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu, compute, utility, graphics]
    restart: unless-stopped
    stop_grace_period: 30s

volumes:
  fusiond-data:
